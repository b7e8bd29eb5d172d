//! Overlays for Foxglove Studio: `foxglove.ImageAnnotations` JSON for one decoded frame.
//!
//! Boxes around detections (green when the track is identified, yellow otherwise), grey boxes
//! around rejected proposals, and a label with the track number and decoded identifier.

use serde_json::{json, Value};

use crate::pipeline::Decoder;

fn stamp(t_ns: u64) -> Value {
    json!({"sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000})
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

fn rect(t_ns: u64, x0: f64, y0: f64, x1: f64, y1: f64, c: &Value) -> Value {
    json!({
        "timestamp": stamp(t_ns),
        "type": 2, // LINE_LOOP
        "points": [{"x": x0, "y": y0}, {"x": x1, "y": y0}, {"x": x1, "y": y1}, {"x": x0, "y": y1}],
        "outline_color": c,
        "outline_colors": [],
        "fill_color": color(0.0, 0.0, 0.0, 0.0),
        "thickness": 1.0
    })
}

/// The annotations of the frame the decoder processed last, at time `t_ns`.
pub fn frame_annotations(dec: &Decoder, t_ns: u64) -> Value {
    let mut points = Vec::new();
    let mut texts = Vec::new();
    let grey = color(0.5, 0.5, 0.5, 0.8);
    for r in dec.detector().rejected().iter().take(200) {
        let b = &r.blob;
        points.push(rect(
            t_ns,
            f64::from(b.x0) - 0.5,
            f64::from(b.y0) - 0.5,
            f64::from(b.x1) + 0.5,
            f64::from(b.y1) + 0.5,
            &grey,
        ));
    }
    for (d, num) in dec
        .detector()
        .detections()
        .iter()
        .zip(dec.detection_tracks())
    {
        let track = num.and_then(|n| dec.active_tracks().iter().find(|t| t.number == n));
        // Green only for an identification; a best guess is not one.
        let decided = track
            .map(|t| t.signal.identification())
            .and_then(|i| i.id.map(|id| (id, i.confidence)));
        let c = if decided.is_some() {
            color(0.1, 1.0, 0.2, 1.0)
        } else {
            color(1.0, 0.9, 0.1, 1.0)
        };
        let b = &d.blob;
        let m = 3.0;
        points.push(rect(
            t_ns,
            f64::from(b.x0) - m,
            f64::from(b.y0) - m,
            f64::from(b.x1) + m,
            f64::from(b.y1) + m,
            &c,
        ));
        let label = match (num, decided) {
            (Some(n), Some((id, conf))) => format!("T{n} {id} {:.1}%", conf * 100.0),
            (Some(n), None) => format!("T{n}"),
            (None, _) => "new".to_string(),
        };
        texts.push(json!({
            "timestamp": stamp(t_ns),
            "position": {"x": f64::from(b.x1) + m + 2.0, "y": f64::from(b.y0) - m},
            "text": label,
            "font_size": 14.0,
            "text_color": c,
            "background_color": color(0.0, 0.0, 0.0, 0.6)
        }));
    }
    json!({"circles": [], "points": points, "texts": texts})
}
