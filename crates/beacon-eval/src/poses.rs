//! Vehicle poses from a capture: each frame through the decoder and the localizer
//! ([`CaptureLocalizer`]), scored against the capture's ground truth when it has some, and
//! written as CSV ([`PoseCsv`]) and as Foxglove pose and fix channels of an MCAP through the
//! capture writer ([`PoseMcap`]).

use beacon_capture::outfile::OutFile;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use beacon_capture::foxglove::messages::{LocationFix, Pose, PoseInFrame, Quaternion};
use beacon_capture::foxglove_msgs::timestamp;
use beacon_capture::{CaptureWriter, Frame, WriterOptions};
use beacon_core::Id;
use beacon_localize::{
    BeaconMap, Camera, EnuFrame, Localizer, LocalizerConfig, Observation, PoseEstimate,
};
use host_decoder::pipeline::DecoderConfig;
use host_decoder::session::{DecodeSession, SessionOptions};
use nalgebra::Vector3;
use serde::Serialize;

use crate::accuracy::{Evaluator, Metrics};
use crate::error::{Error, Result};
use crate::localization::observations_of;
use crate::sensors::{RecordedSensors, SensorStats};
use crate::truth::TruthFrame;

/// One line of the pose output.
#[derive(Debug, Clone, Serialize)]
pub struct PoseRow {
    /// The estimate.
    #[serde(flatten)]
    pub pose: PoseEstimate,
    /// WGS84 latitude of the vehicle reference point (maps tied to WGS84).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latitude: Option<f64>,
    /// WGS84 longitude.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub longitude: Option<f64>,
    /// WGS84 ellipsoidal height.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub altitude: Option<f64>,
    /// Map identifiers of the beacons used.
    pub beacons: Vec<String>,
}

/// The JSON report of `irbeacon localize`.
#[derive(Debug, Serialize)]
pub struct PoseReport<'a> {
    /// The capture.
    pub capture: String,
    /// The beacon map file.
    pub map: String,
    /// Where the camera came from (a file, or the capture's camera-info channel).
    pub camera: String,
    /// What became of the odometry, IMU and GNSS messages of the capture.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensors: Option<&'a SensorStats>,
    /// Frames read.
    pub frames: usize,
    /// Frames with a fix.
    pub fixes: usize,
    /// Set when the capture could not be read to its end; the poses before it are kept.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Accuracy against the capture's ground truth, when it has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub evaluation: Option<&'a Metrics>,
    /// Every pose.
    pub poses: &'a [PoseRow],
}

/// Decoder and localizer over the frames of one capture.
#[derive(Debug)]
pub struct CaptureLocalizer {
    session: DecodeSession,
    localizer: Localizer,
    geo: Option<EnuFrame>,
    truth: Vec<TruthFrame>,
    next_truth: usize,
    evaluator: Evaluator,
    observations: Vec<Observation>,
    sensors: Option<RecordedSensors>,
}

impl CaptureLocalizer {
    /// A decoder for the map's identifiers with `decoder`, a localizer with `filter`, and the
    /// capture's ground truth in time order (empty if none).
    pub fn new(
        map: BeaconMap,
        camera: Camera,
        decoder: DecoderConfig,
        filter: LocalizerConfig,
        truth: Vec<TruthFrame>,
    ) -> Result<CaptureLocalizer> {
        let ids: Vec<Id> = map.ids().collect();
        let geo = map.frame().copied();
        Ok(CaptureLocalizer {
            session: DecodeSession::new("capture", decoder, &ids, SessionOptions::default())?,
            localizer: Localizer::new(map, camera, filter)?,
            geo,
            truth,
            next_truth: 0,
            evaluator: Evaluator::new(),
            observations: Vec::new(),
            sensors: None,
        })
    }

    /// The map's geodetic frame, if it is tied to WGS84 (GNSS fixes need it).
    pub fn geo(&self) -> Option<&EnuFrame> {
        self.geo.as_ref()
    }

    /// Also feeds these sensor measurements to the localizer, each before the first frame
    /// that is not older than it.
    pub fn with_sensors(mut self, sensors: RecordedSensors) -> CaptureLocalizer {
        self.sensors = Some(sensors);
        self
    }

    /// What became of the sensor messages so far (`None` without [`Self::with_sensors`]).
    pub fn sensor_stats(&self) -> Option<&SensorStats> {
        self.sensors.as_ref().map(RecordedSensors::stats)
    }

    /// Whether the map is tied to WGS84 (poses carry latitude and longitude).
    pub fn has_geo(&self) -> bool {
        self.geo.is_some()
    }

    /// Decodes one frame and updates the localizer: the pose, if there is an estimate.
    pub fn process(&mut self, frame: &Frame<'_>) -> Result<Option<PoseRow>> {
        self.session.feed(Ok(*frame), &mut ())?;
        observations_of(self.session.decoder(), &mut self.observations);
        if let Some(s) = self.sensors.as_mut() {
            s.feed_until(&mut self.localizer, frame.t_ns);
        }
        let estimate = self.localizer.update(frame.t_ns, &self.observations);
        while self
            .truth
            .get(self.next_truth)
            .is_some_and(|t| t.t_ns < frame.t_ns)
        {
            self.next_truth += 1;
        }
        if let Some(t) = self
            .truth
            .get(self.next_truth)
            .filter(|t| t.t_ns == frame.t_ns)
        {
            self.evaluator
                .add(&t.pose(), t.any_in_view(), estimate.as_ref());
        }
        let Some(pose) = estimate else {
            return Ok(None);
        };
        let geo = self
            .geo
            .map(|g| g.to_geodetic(&Vector3::new(pose.x, pose.y, 0.0)));
        Ok(Some(PoseRow {
            pose,
            latitude: geo.map(|g| g.lat_deg),
            longitude: geo.map(|g| g.lon_deg),
            altitude: geo.map(|g| g.height_m),
            beacons: self
                .localizer
                .used_ids()
                .iter()
                .map(Id::to_string)
                .collect(),
        }))
    }

    /// Accuracy against the ground truth (`None` when the capture has none).
    pub fn metrics(&self) -> Option<Metrics> {
        (!self.truth.is_empty()).then(|| self.evaluator.metrics())
    }
}

/// Poses as CSV, one line per pose, written as they come.
#[derive(Debug)]
pub struct PoseCsv {
    path: PathBuf,
    out: BufWriter<OutFile>,
}

impl PoseCsv {
    /// Creates `path` and writes the header.
    pub fn create(path: &Path) -> Result<PoseCsv> {
        let file = OutFile::create(path)?;
        let mut w = PoseCsv {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
        };
        writeln!(
            w.out,
            "t_ns,mode,x,y,heading_deg,speed,yaw_rate,sigma_x,sigma_y,sigma_heading_deg,\
             beacons_used,beacons_rejected,latitude,longitude"
        )
        .map_err(|e| Error::io(&w.path, e))?;
        Ok(w)
    }

    /// Writes one pose.
    pub fn write(&mut self, r: &PoseRow) -> Result<()> {
        let p = &r.pose;
        let c = &p.covariance;
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.9}"));
        let mode = serde_json::to_value(p.mode)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned));
        writeln!(
            self.out,
            "{},{},{:.4},{:.4},{:.4},{:.3},{:.5},{:.4},{:.4},{:.4},{},{},{},{}",
            p.t_ns,
            mode.unwrap_or_default(),
            p.x,
            p.y,
            p.heading.to_degrees(),
            p.speed,
            p.yaw_rate,
            c[0][0].max(0.0).sqrt(),
            c[1][1].max(0.0).sqrt(),
            c[2][2].max(0.0).sqrt().to_degrees(),
            p.beacons_used,
            p.beacons_rejected,
            opt(r.latitude),
            opt(r.longitude)
        )
        .map_err(|e| Error::io(&self.path, e))
    }

    /// Flushes the file and gives it its name.
    pub fn finish(self) -> Result<()> {
        let file = self
            .out
            .into_inner()
            .map_err(|e| Error::io(&self.path, e.into_error()))?;
        Ok(file.commit()?)
    }
}

/// Poses as `foxglove_msgs/msg/PoseInFrame` (map frame, `/irbeacon/pose`) and, for maps tied
/// to WGS84, `foxglove_msgs/msg/LocationFix` (`/irbeacon/location`), written through the
/// capture writer.
#[derive(Debug)]
pub struct PoseMcap {
    writer: CaptureWriter,
    with_location: bool,
}

impl PoseMcap {
    /// Creates `path`; `with_location` adds a location fix to every pose that has latitude
    /// and longitude.
    pub fn create(path: &Path, with_location: bool) -> Result<PoseMcap> {
        Ok(PoseMcap {
            writer: CaptureWriter::create(path, &WriterOptions::default())?,
            with_location,
        })
    }

    /// Writes one pose (and its location fix).
    pub fn write(&mut self, r: &PoseRow) -> Result<()> {
        let p = &r.pose;
        let (s, c) = (0.5 * p.heading).sin_cos();
        let pose = PoseInFrame {
            timestamp: Some(timestamp(p.t_ns)),
            frame_id: "map".into(),
            pose: Some(Pose {
                position: Some(beacon_capture::foxglove::messages::Vector3 {
                    x: p.x,
                    y: p.y,
                    z: 0.0,
                }),
                orientation: Some(Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: s,
                    w: c,
                }),
            }),
        };
        self.writer.write_pose(p.t_ns, &pose)?;
        if let (true, Some(latitude), Some(longitude), Some(altitude)) =
            (self.with_location, r.latitude, r.longitude, r.altitude)
        {
            // East-north-up covariance, as LocationFix (like NavSatFix) expects; the height is
            // not estimated: its variance says so.
            let cv = &p.covariance;
            let fix = LocationFix {
                timestamp: Some(timestamp(p.t_ns)),
                frame_id: "map".into(),
                latitude,
                longitude,
                altitude,
                position_covariance: vec![
                    cv[0][0], cv[0][1], 0.0, cv[1][0], cv[1][1], 0.0, 0.0, 0.0, 1e4,
                ],
                // KNOWN for a fix, APPROXIMATED while coasting.
                position_covariance_type: if p.has_fix() { 3 } else { 1 },
                ..LocationFix::default()
            };
            self.writer.write_fix(p.t_ns, &fix)?;
        }
        Ok(())
    }

    /// Writes the summary and closes the file.
    pub fn finish(self) -> Result<()> {
        Ok(self.writer.finish()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localization::{scenario_camera, scenario_map};
    use beacon_sim::{Lighting, Scenario, Simulator};

    /// The first `seconds` of the street through a 640x360 crop (the same focal length).
    fn street(seconds: f64) -> Scenario {
        let mut sc = Scenario::street(Lighting::Night);
        sc.duration_s = seconds;
        sc.camera.width = 640;
        sc.camera.height = 360;
        sc
    }

    #[test]
    fn a_street_capture_gives_poses_scored_against_its_truth() {
        let sc = street(3.0);
        let sim = Simulator::new(sc.clone(), 7).unwrap();
        let mut session = CaptureLocalizer::new(
            scenario_map(&sc).unwrap(),
            scenario_camera(&sc).unwrap(),
            DecoderConfig::robust(),
            LocalizerConfig::default(),
            Vec::new(),
        )
        .unwrap();
        assert!(!session.has_geo());
        let mut buf = vec![0u8; 640 * 360];
        let mut truth = Vec::new();
        let mut frames = Vec::new();
        for i in 0..sim.frame_count() {
            let t = sim.render(i, &mut buf);
            truth.push(TruthFrame::from_sim(&t));
            frames.push(buf.clone());
        }
        let mut scored = CaptureLocalizer::new(
            scenario_map(&sc).unwrap(),
            scenario_camera(&sc).unwrap(),
            DecoderConfig::robust(),
            LocalizerConfig::default(),
            truth.clone(),
        )
        .unwrap();
        let mut rows = Vec::new();
        for (i, px) in frames.iter().enumerate() {
            let f = Frame::new_checked(i, truth[i].t_ns, 640, 360, 640, px).unwrap();
            let a = session.process(&f).unwrap();
            let b = scored.process(&f).unwrap();
            assert_eq!(a.is_some(), b.is_some());
            rows.extend(b);
        }
        assert!(session.metrics().is_none(), "no truth, no scores");
        let m = scored.metrics().unwrap();
        assert_eq!(m.frames, 300);
        // The open-set decoder needs about two and a half loops of bits (about 2.1 s) before it
        // names a beacon and the first fix comes; from then on every frame has one.
        assert!(m.first_fix_s.is_some_and(|t| t < 2.8), "{m:?}");
        assert!(
            m.availability_after_first_fix == 1.0 && m.position.rmse < 0.5,
            "{m:?}"
        );
        assert!(rows.iter().all(|r| r.latitude.is_none()));
        assert!(rows
            .iter()
            .any(|r| r.pose.has_fix() && !r.beacons.is_empty()));

        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("poses.csv");
        let mut w = PoseCsv::create(&csv).unwrap();
        for r in &rows {
            w.write(r).unwrap();
        }
        w.finish().unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(text.lines().count(), rows.len() + 1);
        assert!(text.starts_with("t_ns,mode,x,y,heading_deg"));

        let mcap = dir.path().join("poses.mcap");
        let mut w = PoseMcap::create(&mcap, false).unwrap();
        for r in &rows {
            w.write(r).unwrap();
        }
        w.finish().unwrap();
        // One foxglove_msgs/msg/PoseInFrame CDR message per pose, at the frame time (the file
        // has no image, so it is read with the mcap crate rather than as a capture).
        let bytes = std::fs::read(&mcap).unwrap();
        let mut poses = Vec::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert_eq!(m.channel.topic, beacon_capture::POSE_TOPIC);
            assert_eq!(m.channel.message_encoding, "cdr");
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(
                (schema.name.as_str(), schema.encoding.as_str()),
                ("foxglove_msgs/msg/PoseInFrame", "ros2msg")
            );
            let msg: PoseInFrame = beacon_capture::ros::decode_message(&m.data).unwrap();
            poses.push((m.log_time, msg));
        }
        assert_eq!(poses.len(), rows.len());
        for ((t_ns, msg), r) in poses.iter().zip(&rows) {
            assert_eq!(*t_ns, r.pose.t_ns);
            assert_eq!(msg.frame_id, "map");
            let pos = msg.pose.unwrap().position.unwrap();
            assert_eq!((pos.x, pos.y), (r.pose.x, r.pose.y));
            let q = msg.pose.unwrap().orientation.unwrap();
            assert!((q.z * q.z + q.w * q.w - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn writers_name_the_file_they_cannot_create() {
        let bad = Path::new("/nonexistent-dir/poses.csv");
        let e = PoseCsv::create(bad).unwrap_err().to_string();
        assert!(e.contains("/nonexistent-dir/poses.csv"), "{e}");
        let e = PoseMcap::create(Path::new("/nonexistent-dir/p.mcap"), true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent-dir/p"), "{e}");
    }
}
