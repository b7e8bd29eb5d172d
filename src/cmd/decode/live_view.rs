//! `decode --live-view`: a running decode published on the Foxglove SDK's WebSocket server,
//! so that Foxglove (Open connection, Foxglove WebSocket) shows it as it happens.
//!
//! Channels, all on one [`foxglove::Context`] of their own (so nothing else logs there):
//! - [`IMAGE_TOPIC`] (`foxglove.RawImage`, `mono8`): the frames at full size, but at most
//!   `--live-view-fps` of them a second (a 1600x1200 stream at 100 Hz is 190 MB/s);
//! - [`ANNOTATIONS_TOPIC`] (`foxglove.ImageAnnotations`): the overlay of each published
//!   frame, stamped with its frame time as the image is, so the Image panel pairs them;
//! - [`EVENTS_TOPIC`] (JSON, contracts §4): every recognition and track end the moment it
//!   happens, whatever the image rate.
//!
//! Messages are logged with the frame time as log time. Nothing is encoded for a channel no
//! client subscribes to, so an idle live view costs the decode next to nothing.

use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::{Context as _, Result};
use beacon_capture::foxglove::bytes::Bytes;
use beacon_capture::foxglove::messages::{ImageAnnotations, RawImage};
use beacon_capture::foxglove::{
    Channel, Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use beacon_capture::foxglove_msgs::timestamp;
use beacon_capture::Frame;
use host_decoder::pipeline::Decoder;
use host_decoder::DecodeEvent;

/// Topic of the published frames.
pub const IMAGE_TOPIC: &str = "/irbeacon/live/image";
/// Topic of the overlays of the published frames.
pub const ANNOTATIONS_TOPIC: &str = "/irbeacon/live/annotations";
/// Topic of the decoder events (contracts §4 JSON).
pub const EVENTS_TOPIC: &str = "/irbeacon/events";
/// The default address of `--live-view`.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// JSON schema of an events message (contracts §4), in the plain `properties` form that
/// Foxglove's JSON-schema parser takes.
const EVENTS_SCHEMA: &str = r#"{"type":"object","title":"irbeacon decoder event","properties":{"type":{"type":"string","enum":["recognition","track_end"]},"t_ns":{"type":"integer"},"track":{"type":"integer"},"beacon":{"type":"string"},"confidence":{"type":"number"},"x":{"type":"number"},"y":{"type":"number"}},"required":["type","t_ns","track"]}"#;

/// The live view of one decode: the server and its channels.
pub struct LiveView {
    /// Held for the channels and the server, which only refer to it weakly.
    _ctx: Arc<Context>,
    server: Option<WebSocketServerHandle>,
    image: Channel<RawImage>,
    annotations: Channel<ImageAnnotations>,
    events: Arc<RawChannel>,
    min_period_ns: u64,
    last_image_ns: Option<u64>,
    line: Vec<u8>,
}

impl LiveView {
    /// Starts the server on `addr` (port 0: any free port), publishing at most `image_fps`
    /// frames a second.
    pub fn start(addr: SocketAddr, image_fps: f64) -> Result<LiveView> {
        anyhow::ensure!(
            image_fps.is_finite() && image_fps > 0.0,
            "--live-view-fps {image_fps} is not a positive rate"
        );
        let ctx = Context::new();
        let image = ctx.channel_builder(IMAGE_TOPIC).build::<RawImage>();
        let annotations = ctx
            .channel_builder(ANNOTATIONS_TOPIC)
            .build::<ImageAnnotations>();
        let events = ctx
            .channel_builder(EVENTS_TOPIC)
            .message_encoding("json")
            .schema(Schema::new(
                "irbeacon.DecodeEvent",
                "jsonschema",
                EVENTS_SCHEMA.as_bytes(),
            ))
            .build_raw()
            .context("cannot create the live view's events channel")?;
        let server = WebSocketServer::new()
            .name("irbeacon decode")
            .context(&ctx)
            .bind(addr.ip().to_string(), addr.port())
            .start_blocking()
            .with_context(|| format!("cannot start the live view on {addr}"))?;
        note!(
            "live view: {} (Foxglove: Open connection, Foxglove WebSocket)",
            url(addr.ip(), server.port())
        );
        if !addr.ip().is_loopback() {
            note!("warning: the live view on {addr} is open to the network (no authentication)");
        }
        Ok(LiveView {
            _ctx: ctx,
            server: Some(server),
            image,
            annotations,
            events,
            min_period_ns: (1e9 / image_fps).round() as u64,
            last_image_ns: None,
            line: Vec::with_capacity(1024),
        })
    }

    /// Publishes what the decoder made of `frame` (just processed): its events, and the frame
    /// with its overlay when the image rate allows.
    pub fn publish(&mut self, frame: &Frame<'_>, dec: &Decoder) {
        let t = frame.t_ns;
        self.publish_events(dec);
        // Frame times may step back (a camera reset): publish again at once then.
        let due = self
            .last_image_ns
            .is_none_or(|last| t < last || t - last >= self.min_period_ns);
        if !due || !(self.image.has_sinks() || self.annotations.has_sinks()) {
            return;
        }
        self.last_image_ns = Some(t);
        if self.image.has_sinks() {
            let mut data = Vec::with_capacity(frame.width as usize * frame.height as usize);
            for y in 0..frame.height {
                data.extend_from_slice(frame.row(y));
            }
            let img = RawImage {
                timestamp: Some(timestamp(t)),
                frame_id: "camera".into(),
                width: frame.width,
                height: frame.height,
                encoding: "mono8".into(),
                step: frame.width,
                data: Bytes::from(data),
            };
            self.image.log_with_time(&img, t);
        }
        if self.annotations.has_sinks() {
            let ann = host_decoder::annotate::frame_annotations(dec, t);
            self.annotations.log_with_time(&ann, t);
        }
    }

    /// Publishes the decoder's latest events (those of the frame just processed, or of
    /// `Decoder::finish`), each logged at its own time.
    pub fn publish_events(&mut self, dec: &Decoder) {
        if !self.events.has_sinks() {
            return;
        }
        for e in dec.events() {
            let t = match *e {
                DecodeEvent::Recognition { t_ns, .. } | DecodeEvent::TrackEnd { t_ns, .. } => t_ns,
            };
            self.line.clear();
            // Serialising a JSON value into a Vec cannot fail.
            if serde_json::to_writer(&mut self.line, e).is_ok() {
                self.events
                    .log_with_meta(&self.line, PartialMetadata { log_time: Some(t) });
            }
        }
    }

    /// Stops the server: clients get a close message and [`SHUTDOWN_WAIT`] to answer it;
    /// a client that does not (a stuck viewer) is cut off, so the decode still ends.
    pub fn stop(mut self) {
        if let Some(s) = self.server.take() {
            let graceful = s.stop();
            let (done_tx, done_rx) = std::sync::mpsc::channel();
            let waiter = std::thread::Builder::new()
                .name("live-view-stop".into())
                .spawn(move || {
                    graceful.wait_blocking();
                    let _ = done_tx.send(());
                });
            if waiter.is_ok() {
                let _ = done_rx.recv_timeout(SHUTDOWN_WAIT);
            }
        }
    }
}

/// How long a stopping server waits for its clients to close.
const SHUTDOWN_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// The address of `--live-view[=ADDR]`.
pub fn parse_addr(s: &str) -> Result<SocketAddr, String> {
    s.parse()
        .map_err(|_| format!("'{s}' is not an address IP:PORT (like {DEFAULT_ADDR})"))
}

/// The WebSocket URL of a server at `ip`, `port` (IPv6 addresses in brackets).
fn url(ip: std::net::IpAddr, port: u16) -> String {
    format!("ws://{}", SocketAddr::new(ip, port))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_are_valid_for_both_address_families() {
        let v4 = parse_addr("127.0.0.1:0").unwrap().ip();
        let v6 = parse_addr("[::1]:0").unwrap().ip();
        assert_eq!(url(v4, 8765), "ws://127.0.0.1:8765");
        assert_eq!(url(v6, 41234), "ws://[::1]:41234");
    }

    #[test]
    fn addresses_are_ip_and_port() {
        assert_eq!(parse_addr(DEFAULT_ADDR).unwrap().port(), 8765);
        assert!(parse_addr("[::1]:0").unwrap().ip().is_loopback());
        assert!(parse_addr("localhost").unwrap_err().contains("IP:PORT"));
    }

    #[test]
    fn the_events_schema_is_json_with_properties() {
        let v: serde_json::Value = serde_json::from_str(EVENTS_SCHEMA).unwrap();
        for k in ["type", "t_ns", "track", "beacon", "confidence", "x", "y"] {
            assert!(v["properties"][k]["type"].is_string(), "{k}");
        }
    }
}
