//! One request at a time to a beacon, with sequence numbers, a timeout and retries of the
//! requests that are safe to repeat.

use std::time::{Duration, Instant};

use beacon_core::Id;
use beacon_proto::{Deframer, Error as ProtoError, Info, Request, Response, MAX_WIRE, VERSION};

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

/// A starting sequence number that differs between runs, so that a stale answer left over
/// from an earlier client is unlikely to carry the number of our first request.
fn initial_seq() -> u8 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    (nanos ^ std::process::id())
        .to_le_bytes()
        .iter()
        .fold(0u8, |a, b| a ^ b)
}

/// What came back for one attempt.
#[derive(Debug)]
enum Answer {
    /// The answer to our request.
    Response(Response),
    /// The beacon could not read a frame (sequence number 0) and said why.
    Unreadable(ProtoError),
    /// Nothing within the timeout.
    Timeout,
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
            seq: initial_seq(),
            timeout: DEFAULT_TIMEOUT,
            retries: DEFAULT_RETRIES,
            deframer: Deframer::new(),
            synced: false,
        }
    }

    /// Sets the last sequence number used (the next request uses the one after it).
    pub fn with_last_seq(mut self, seq: u8) -> Self {
        self.seq = seq;
        self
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

    /// Sends `request` and waits for its answer. An idempotent request whose answer does not
    /// come, or that the beacon could not read (a frame-level error with sequence number 0),
    /// is sent again up to the retry count; a request that is not ([`Request::Reset`]) is
    /// sent once. What the beacon said is never lost: a rejection is
    /// [`Error::Rejected`] with its reason, unreadable requests end in [`Error::Unreadable`]
    /// with the beacon's last reason, and frames of another protocol version in
    /// [`Error::VersionMismatch`].
    pub fn request(&mut self, request: Request) -> Result<Response, Error> {
        let name = request_name(&request);
        if !self.synced {
            // A lone delimiter ends whatever partial frame the beacon may still hold.
            self.transport.send(&[0])?;
            self.synced = true;
        }
        let attempts = if request.is_idempotent() {
            self.retries.saturating_add(1)
        } else {
            1
        };
        let mut unreadable = None;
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
            match self.await_answer(seq, name)? {
                Answer::Response(Response::Error(error)) => {
                    return Err(Error::Rejected {
                        request: name,
                        error,
                    })
                }
                Answer::Response(r) => return Ok(r),
                Answer::Unreadable(e) => unreadable = Some(e),
                Answer::Timeout => {}
            }
        }
        let port = self.transport.name().to_owned();
        let timeout_ms = self.timeout.as_millis() as u64;
        Err(match unreadable {
            Some(error) => Error::Unreadable {
                port,
                request: name,
                attempts,
                error,
            },
            None if !request.is_idempotent() => Error::NotRetried {
                port,
                request: name,
                timeout_ms,
            },
            None => Error::NoAnswer {
                port,
                attempts,
                timeout_ms,
            },
        })
    }

    /// Reads until the answer with `seq` arrives, the beacon says it could not read our
    /// frame, or the timeout passes. Stale answers and garbage are skipped; a frame of
    /// another protocol version ends the request.
    fn await_answer(&mut self, seq: u8, name: &'static str) -> Result<Answer, Error> {
        let deadline = Instant::now() + self.timeout;
        let mut buf = [0u8; 256];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(Answer::Timeout);
            }
            let n = self.transport.recv(&mut buf, left)?;
            for &b in &buf[..n] {
                let Some(frame) = self.deframer.push(b) else {
                    continue;
                };
                let frame = match frame {
                    Ok(f) => f,
                    Err(ProtoError::BadVersion { found }) => {
                        return Err(Error::VersionMismatch {
                            port: self.transport.name().to_owned(),
                            beacon: found,
                            host: VERSION,
                            advice: if found > VERSION {
                                "update irbeacon"
                            } else {
                                "update the beacon's firmware (beacon-fw)"
                            },
                        })
                    }
                    // Line noise: the beacon's answer, if any, is still to come.
                    Err(_) => continue,
                };
                let parsed = Response::parse(&frame);
                match (frame.seq(), parsed) {
                    (s, Ok(r)) if s == seq => return Ok(Answer::Response(r)),
                    (0, Ok(Response::Error(e))) => return Ok(Answer::Unreadable(e)),
                    (s, Err(e)) if s == seq => {
                        return Err(Error::Unexpected {
                            request: name,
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

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_fw::{Beacon, RamStore, Session};
    use beacon_proto::Field;

    /// The firmware logic behind an in-memory byte pipe, with faults to inject.
    struct Loopback {
        beacon: Beacon,
        store: RamStore,
        session: Session,
        inbox: Vec<u8>,
        /// Flip a bit in this many of the next requests (the beacon sees a CRC error).
        corrupt: u32,
        /// Swallow this many of the next answers.
        drop_answers: u32,
        sends: u32,
    }

    impl Loopback {
        fn new() -> Self {
            let mut store = RamStore::erased();
            let beacon = Beacon::boot(&mut store, 0, beacon_proto::ResetReason::PowerOn);
            Loopback {
                beacon,
                store,
                session: Session::new(),
                inbox: Vec::new(),
                corrupt: 0,
                drop_answers: 0,
                sends: 0,
            }
        }
    }

    impl Transport for Loopback {
        fn name(&self) -> &str {
            "loopback"
        }

        fn send(&mut self, bytes: &[u8]) -> Result<(), Error> {
            self.sends += 1;
            let mut bytes = bytes.to_vec();
            if self.corrupt > 0 && bytes.len() > 3 {
                self.corrupt -= 1;
                bytes[2] ^= 0x01;
            }
            let mut out = Vec::new();
            self.session
                .feed(&bytes, &mut self.beacon, &mut self.store, 1_000, |r| {
                    out.extend_from_slice(r)
                });
            if !out.is_empty() {
                if self.drop_answers > 0 {
                    self.drop_answers -= 1;
                } else {
                    self.inbox.extend_from_slice(&out);
                }
            }
            Ok(())
        }

        fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, Error> {
            if self.inbox.is_empty() {
                std::thread::sleep(timeout.min(Duration::from_millis(5)));
                return Ok(0);
            }
            let n = self.inbox.len().min(buf.len());
            buf[..n].copy_from_slice(&self.inbox[..n]);
            self.inbox.drain(..n);
            Ok(n)
        }
    }

    fn client(l: Loopback) -> Client<Loopback> {
        Client::new(l)
            .with_timeout(Duration::from_millis(30))
            .with_retries(2)
            .with_last_seq(0)
    }

    #[test]
    fn a_corrupted_request_is_sent_again() {
        let mut l = Loopback::new();
        l.corrupt = 1;
        let mut c = client(l);
        c.set_brightness(42).unwrap();
        let l = c.transport_mut();
        // Resync delimiter, the corrupted attempt, the retry.
        assert_eq!(l.sends, 3);
        assert_eq!(l.beacon.config().brightness, 42);
    }

    #[test]
    fn a_lost_answer_is_waited_for_then_retried() {
        let mut l = Loopback::new();
        l.drop_answers = 2;
        let mut c = client(l);
        assert_eq!(c.info().unwrap().bit_period_us, 70_000);
        assert_eq!(c.transport_mut().sends, 4);
    }

    #[test]
    fn no_answer_after_all_retries_names_port_attempts_and_timeout() {
        let mut l = Loopback::new();
        l.drop_answers = 10;
        let mut c = client(l);
        let e = c.info().unwrap_err();
        assert_eq!(
            e.to_string(),
            "no beacon answered on loopback: 3 attempt(s) of 30 ms each \
             (is the beacon plugged in and is this its port?)"
        );
    }

    #[test]
    fn stale_answers_and_garbage_are_skipped() {
        let mut l = Loopback::new();
        let mut w = [0u8; MAX_WIRE];
        let n = Response::Done.encode(200, &mut w).unwrap();
        l.inbox.extend_from_slice(&[0x13, 0x37, 0x00]);
        l.inbox.extend_from_slice(&w[..n]);
        let mut c = client(l);
        // The first request uses seq 1; the stale seq-200 answer must not satisfy it.
        assert!(matches!(
            c.request(Request::GetInfo).unwrap(),
            Response::Info(_)
        ));
    }

    #[test]
    fn a_request_the_beacon_never_reads_reports_the_beacons_reason() {
        let mut l = Loopback::new();
        l.corrupt = 10;
        let mut c = client(l);
        let e = c.set_brightness(42).unwrap_err();
        assert!(
            matches!(
                e,
                Error::Unreadable {
                    attempts: 3,
                    error: ProtoError::BadCrc { .. },
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(
            e.to_string().starts_with(
                "the beacon on loopback could not read the brightness request (3 attempt(s)): \
                 CRC mismatch"
            ),
            "{e}"
        );
    }

    #[test]
    fn reset_is_sent_once() {
        let mut l = Loopback::new();
        l.drop_answers = 5;
        let mut c = client(l);
        let e = c.reset().unwrap_err();
        assert!(matches!(e, Error::NotRetried { .. }), "{e:?}");
        assert!(e.to_string().contains("it was not sent again"), "{e}");
        // The resync delimiter and a single reset.
        assert_eq!(c.transport_mut().sends, 2);
        // Without the fault it is answered.
        c.transport_mut().drop_answers = 0;
        c.reset().unwrap();
    }

    /// A beacon that answers everything with a frame of another protocol version.
    struct OtherVersion(u8, Vec<u8>);
    impl Transport for OtherVersion {
        fn name(&self) -> &str {
            "old"
        }
        fn send(&mut self, bytes: &[u8]) -> Result<(), Error> {
            if bytes.len() > 1 {
                let body = [self.0, 0x82, 1];
                let crc = beacon_proto::crc16(&body).to_le_bytes();
                let mut w = [0u8; 16];
                let n = beacon_proto::cobs::encode(
                    &[body[0], body[1], body[2], crc[0], crc[1]],
                    &mut w,
                )
                .unwrap();
                self.1.extend_from_slice(&w[..n]);
                self.1.push(0);
            }
            Ok(())
        }
        fn recv(&mut self, buf: &mut [u8], _: Duration) -> Result<usize, Error> {
            let n = self.1.len().min(buf.len());
            buf[..n].copy_from_slice(&self.1[..n]);
            self.1.drain(..n);
            Ok(n)
        }
    }

    #[test]
    fn another_protocol_version_is_named_not_retried() {
        let mut c = Client::new(OtherVersion(1, Vec::new()))
            .with_timeout(Duration::from_millis(30))
            .with_last_seq(0);
        let e = c.info().unwrap_err();
        assert_eq!(
            e.to_string(),
            "the beacon on old speaks configuration protocol version 1, this irbeacon speaks \
             version 2: update the beacon's firmware (beacon-fw)"
        );
        let mut c =
            Client::new(OtherVersion(3, Vec::new())).with_timeout(Duration::from_millis(30));
        let e = c.info().unwrap_err();
        assert!(
            matches!(
                e,
                Error::VersionMismatch {
                    beacon: 3,
                    host: 2,
                    advice: "update irbeacon",
                    ..
                }
            ),
            "{e:?}"
        );
    }

    #[test]
    fn rejections_carry_the_beacons_reason() {
        let mut c = client(Loopback::new());
        let e = c.set_bit_period_us(1).unwrap_err();
        assert_eq!(
            rejection(&e),
            Some(ProtoError::OutOfRange {
                field: Field::BitPeriod,
                value: 1,
                min: 10_000,
                max: 1_000_000
            })
        );
        assert_eq!(
            e.to_string(),
            "beacon rejected set-period: bit period (us) 1 is out of range 10000..=1000000"
        );
        // Exactly one try: a rejection is an answer, not a reason to retry.
        assert_eq!(c.transport_mut().sends, 2);
    }
}
