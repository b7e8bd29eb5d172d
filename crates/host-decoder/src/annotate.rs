//! Overlays for Foxglove: the Foxglove SDK's `ImageAnnotations` of one decoded frame.
//!
//! Boxes around detections (green when the track is identified, yellow otherwise), grey boxes
//! around rejected proposals, and a label with the track number and decoded identifier. Every
//! timestamp is the frame time (the image's `header.stamp`, contracts §1), which is what
//! Foxglove's Image panel matches annotations to images by.

use beacon_capture::foxglove::messages::{
    points_annotation, Color, ImageAnnotations, Point2, PointsAnnotation, TextAnnotation, Timestamp,
};
use beacon_capture::foxglove_msgs::timestamp;

use crate::pipeline::Decoder;

/// At most this many rejected proposals are drawn (a cluttered frame can have thousands).
const MAX_REJECTED: usize = 200;

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn rect(t: Timestamp, x0: f64, y0: f64, x1: f64, y1: f64, c: Option<Color>) -> PointsAnnotation {
    PointsAnnotation {
        timestamp: Some(t),
        r#type: points_annotation::Type::LineLoop as i32,
        points: vec![
            Point2 { x: x0, y: y0 },
            Point2 { x: x1, y: y0 },
            Point2 { x: x1, y: y1 },
            Point2 { x: x0, y: y1 },
        ],
        outline_color: c,
        outline_colors: Vec::new(),
        fill_color: color(0.0, 0.0, 0.0, 0.0),
        thickness: 1.0,
        metadata: Vec::new(),
    }
}

/// The annotations of the frame the decoder processed last, whose frame time is `t_ns`.
pub fn frame_annotations(dec: &Decoder, t_ns: u64) -> ImageAnnotations {
    let t = timestamp(t_ns);
    let mut points = Vec::new();
    let mut texts = Vec::new();
    let grey = color(0.5, 0.5, 0.5, 0.8);
    for r in dec.detector().rejected().iter().take(MAX_REJECTED) {
        let b = &r.blob;
        points.push(rect(
            t,
            f64::from(b.x0) - 0.5,
            f64::from(b.y0) - 0.5,
            f64::from(b.x1) + 0.5,
            f64::from(b.y1) + 0.5,
            grey,
        ));
    }
    let ids = dec.ids();
    for (d, num) in dec
        .detector()
        .detections()
        .iter()
        .zip(dec.detection_tracks())
    {
        let track = num.and_then(|n| dec.active_tracks().iter().find(|t| t.number == n));
        let decided = track
            .and_then(|t| t.signal.leader())
            .map(|l| (l.id, l.confidence))
            .filter(|d| d.1 >= 0.5);
        let c = if decided.is_some() {
            color(0.1, 1.0, 0.2, 1.0)
        } else {
            color(1.0, 0.9, 0.1, 1.0)
        };
        let b = &d.blob;
        let m = 3.0;
        points.push(rect(
            t,
            f64::from(b.x0) - m,
            f64::from(b.y0) - m,
            f64::from(b.x1) + m,
            f64::from(b.y1) + m,
            c,
        ));
        let label = match (num, decided) {
            (Some(n), Some((i, conf))) => format!("T{n} {} {:.0}%", ids[i], conf * 100.0),
            (Some(n), None) => format!("T{n}"),
            (None, _) => "new".to_string(),
        };
        texts.push(TextAnnotation {
            timestamp: Some(t),
            position: Some(Point2 {
                x: f64::from(b.x1) + m + 2.0,
                y: f64::from(b.y0) - m,
            }),
            text: label,
            font_size: 14.0,
            text_color: c,
            background_color: color(0.0, 0.0, 0.0, 0.6),
            metadata: Vec::new(),
        });
    }
    ImageAnnotations {
        timestamp: Some(t),
        circles: Vec::new(),
        points,
        texts,
        metadata: Vec::new(),
    }
}
