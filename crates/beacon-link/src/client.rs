//! One request at a time to a beacon, with sequence numbers, a timeout and retries.

use std::time::{Duration, Instant};

use beacon_core::Id;
use beacon_proto::{Deframer, Error as ProtoError, Info, Request, Response, MAX_WIRE};

use crate::transport::Transport;
use crate::Error;

/// Default time to wait for each answer.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_millis(500);
/// Default number of retries after the first attempt.
pub const DEFAULT_RETRIES: u32 = 2;

/// Name of a request for messages.
pub fn request_name(r: &Request) -> &'static str {
    match r {
        Request::GetInfo => "info",
        Request::SetId(_) => "set-id",
        Request::SetBitPeriod { .. } => "set-period",
        Request::SetBrightness { .. } => "brightness",
        Request::Identify => "identify",
        Request::Test { .. } => "test",
        Request::Save => "save",
        Request::Reset => "reset",
        Request::Run => "run",
        Request::Off => "off",
    }
}

/// A client on one transport.
#[derive(Debug)]
pub struct Client<T> {
    transport: T,
    seq: u8,
    timeout: Duration,
    retries: u32,
    deframer: Deframer,
    synced: bool,
}

impl<T: Transport> Client<T> {
    /// A client with the default timeout and retries.
    pub fn new(transport: T) -> Self {
        Client {
            transport,
            seq: 0,
            timeout: DEFAULT_TIMEOUT,
            retries: DEFAULT_RETRIES,
            deframer: Deframer::new(),
            synced: false,
        }
    }

    /// Sets the time to wait for each answer.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// Sets how often a request is sent again when no valid answer comes.
    pub fn with_retries(mut self, retries: u32) -> Self {
        self.retries = retries;
        self
    }

    /// The transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    fn next_seq(&mut self) -> u8 {
        // 0 is reserved for errors about unreadable frames.
        self.seq = self.seq.checked_add(1).unwrap_or(1).max(1);
        self.seq
    }

    /// Sends `request` and waits for its answer. A request whose answer does not come, or
    /// that the beacon could not read (a frame-level error with sequence number 0), is sent
    /// again up to the retry count. Every request is idempotent, so retries are safe.
    pub fn request(&mut self, request: Request) -> Result<Response, Error> {
        let name = request_name(&request);
        if !self.synced {
            // A lone delimiter ends whatever partial frame the beacon may still hold.
            self.transport.send(&[0])?;
            self.synced = true;
        }
        let attempts = self.retries.saturating_add(1);
        for _ in 0..attempts {
            let seq = self.next_seq();
            let mut wire = [0u8; MAX_WIRE];
            let n = request
                .encode(seq, &mut wire)
                .map_err(|error| Error::Encode {
                    request: name,
                    error,
                })?;
            self.transport.send(&wire[..n])?;
            if let Some(r) = self.await_answer(seq)? {
                return match r {
                    Response::Error(error) => Err(Error::Rejected {
                        request: name,
                        error,
                    }),
                    r => Ok(r),
                };
            }
        }
        Err(Error::NoAnswer {
            port: self.transport.name().to_owned(),
            attempts,
            timeout_ms: self.timeout.as_millis() as u64,
        })
    }

    /// Reads until the answer with `seq` arrives (`Some`), the beacon says it could not read
    /// our frame, or the timeout passes (`None`). Stale answers and garbage are skipped.
    fn await_answer(&mut self, seq: u8) -> Result<Option<Response>, Error> {
        let deadline = Instant::now() + self.timeout;
        let mut buf = [0u8; 256];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let n = self.transport.recv(&mut buf, left)?;
            for &b in &buf[..n] {
                let Some(frame) = self.deframer.push(b) else {
                    continue;
                };
                let Ok(frame) = frame else { continue };
                let parsed = Response::parse(&frame);
                match (frame.seq(), parsed) {
                    (s, Ok(r)) if s == seq => return Ok(Some(r)),
                    (0, Ok(Response::Error(_))) => return Ok(None),
                    (s, Err(e)) if s == seq => {
                        return Err(Error::Unexpected {
                            request: "answer",
                            got: format!("malformed response: {e}"),
                        })
                    }
                    _ => {}
                }
            }
        }
    }

    fn expect_done(&mut self, request: Request) -> Result<(), Error> {
        let name = request_name(&request);
        match self.request(request)? {
            Response::Done => Ok(()),
            other => Err(Error::Unexpected {
                request: name,
                got: format!("{other:?}"),
            }),
        }
    }

    /// Reads the beacon's state.
    pub fn info(&mut self) -> Result<Info, Error> {
        match self.request(Request::GetInfo)? {
            Response::Info(i) => Ok(i),
            other => Err(Error::Unexpected {
                request: "info",
                got: format!("{other:?}"),
            }),
        }
    }

    /// Sets the identifier (the loop restarts at its first bit).
    pub fn set_id(&mut self, id: Id) -> Result<(), Error> {
        self.expect_done(Request::SetId(id))
    }

    /// Sets the bit period in microseconds.
    pub fn set_bit_period_us(&mut self, us: u32) -> Result<(), Error> {
        self.expect_done(Request::SetBitPeriod { us })
    }

    /// Sets the brightness in percent.
    pub fn set_brightness(&mut self, percent: u8) -> Result<(), Error> {
        self.expect_done(Request::SetBrightness { percent })
    }

    /// Blinks for a few seconds.
    pub fn identify(&mut self) -> Result<(), Error> {
        self.expect_done(Request::Identify)
    }

    /// Shows a fixed group mask.
    pub fn test(&mut self, mask: u16) -> Result<(), Error> {
        self.expect_done(Request::Test { mask })
    }

    /// Saves the configuration to flash.
    pub fn save(&mut self) -> Result<(), Error> {
        self.expect_done(Request::Save)
    }

    /// Restarts the beacon (reloads the saved configuration).
    pub fn reset(&mut self) -> Result<(), Error> {
        self.expect_done(Request::Reset)
    }

    /// Loops the identifier again.
    pub fn run(&mut self) -> Result<(), Error> {
        self.expect_done(Request::Run)
    }

    /// Switches all groups off.
    pub fn off(&mut self) -> Result<(), Error> {
        self.expect_done(Request::Off)
    }
}

/// Why a beacon rejected a request, if that is what `e` is.
pub fn rejection(e: &Error) -> Option<ProtoError> {
    match e {
        Error::Rejected { error, .. } => Some(*error),
        _ => None,
    }
}
