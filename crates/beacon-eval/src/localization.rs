//! From decoder to localizer: the observations of a frame ([`observations_of`]), a simulated
//! scenario as a beacon map and a camera, and what became of the observations against the
//! ground truth.

use std::fmt::Write as _;

use beacon_core::Id;
use beacon_localize::{
    BeaconMap, Camera, Distortion, Intrinsics, MapBeacon, MapOptions, Mount, Observation, Outcome,
};
use beacon_sim::Scenario;
use host_decoder::identify::{Decision, IdParams};
use host_decoder::pipeline::Decoder;
use nalgebra::Vector3;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::truth::{TruthFrame, ASSOC_RADIUS_PX};

/// The observations of one frame: tracks seen in it that the decoder identified, and
/// provisional ones ([`provisional_id`]).
///
/// A track counts while the decoder names a beacon of the map on it now (its posterior passes
/// the identification criterion); a best guess counts only as a provisional observation. Wrong identifications are left
/// to the localizer's gate. A detection cut by the image border is left out: its centroid is
/// that of the part inside the image, not of the beacon (tens of pixels off for a close
/// beacon leaving the image). Each observation carries the scatter of its track's recent
/// centroids ([`centroid_scatter`]) as its pixel noise.
pub fn observations_of(dec: &Decoder, out: &mut Vec<Observation>) {
    out.clear();
    let detections = dec.detector().detections();
    let owners = dec.detection_tracks();
    for tr in dec.active_tracks() {
        if tr.missed() != 0 {
            continue;
        }
        let (id, provisional) = match tr.signal.identification().id {
            Some(id) => (id, false),
            None => match provisional_id(tr.signal.decision(), &dec.config().id) {
                Some(id) => (id, true),
                None => continue,
            },
        };
        let detection = owners
            .iter()
            .position(|o| *o == Some(tr.number))
            .and_then(|k| detections.get(k));
        if detection.is_some_and(|d| !d.oriented) {
            continue;
        }
        let (x, y) = tr.position();
        out.push(Observation {
            id,
            pixel: [x, y],
            // The last detections, copied out of the track's segmented path.
            sigma_px: centroid_scatter(tr.path.copy_last(&mut [(0, 0.0, 0.0); SCATTER_WINDOW])),
            provisional,
        });
    }
}

/// The listed identifier a track not yet named points at among beacons: its most probable
/// identifier, listed, within the decoder's error `tolerance` (as for a naming), with a
/// posterior of at least the decoder's `min_among_beacons` (the naming's strict margin,
/// [`host_decoder::identify::Candidate::among_beacons`]) against every other identifier
/// (listed or not) and pattern. Only the hypothesis that the track is no beacon at all is left
/// open: the localizer closes it with the map ([`Observation::provisional`]).
pub fn provisional_id(decision: Option<&Decision>, params: &IdParams) -> Option<Id> {
    let d = decision?;
    let best = d.best?;
    (best.listed.is_some()
        && !d.is_unconfigured
        && best.among_beacons >= params.min_among_beacons
        && best.error_rate <= params.tolerance)
        .then_some(best.id)
}

/// Most recent detections of a track that [`centroid_scatter`] looks at.
pub const SCATTER_WINDOW: usize = 40;
/// Fewest third differences (per axis) for a scatter estimate.
pub const MIN_SCATTER_SAMPLES: usize = 10;

/// The white scatter of a track's centroids, pixels (standard deviation per axis), from its
/// last [`SCATTER_WINDOW`] detections: the third differences of evenly spaced centroids
/// cancel the image motion up to a constant pixel acceleration and leave 20 times the
/// centroid variance; a median (as 1.4826 times the median absolute value) keeps a frame with
/// a glint on the blob from inflating it. `None` with fewer than [`MIN_SCATTER_SAMPLES`]
/// differences. The estimate comes from the data of the track itself, so it follows the
/// blob's brightness, size and the camera's noise without a constant for them.
pub fn centroid_scatter(path: &[(u64, f64, f64)]) -> Option<f64> {
    let recent = &path[path.len().saturating_sub(SCATTER_WINDOW)..];
    let mut d = [0.0f64; 2 * SCATTER_WINDOW];
    let mut n = 0;
    for w in recent.windows(4) {
        let Some(dt) = w[1].0.checked_sub(w[0].0).filter(|&d| d > 0) else {
            continue;
        };
        let even = w.windows(2).all(|p| {
            p[1].0
                .checked_sub(p[0].0)
                .is_some_and(|g| g.abs_diff(dt) * 10 <= dt)
        });
        if !even {
            continue;
        }
        d[n] = (w[3].1 - 3.0 * w[2].1 + 3.0 * w[1].1 - w[0].1).abs();
        d[n + 1] = (w[3].2 - 3.0 * w[2].2 + 3.0 * w[1].2 - w[0].2).abs();
        n += 2;
    }
    if n < 2 * MIN_SCATTER_SAMPLES {
        return None;
    }
    let d = &mut d[..n];
    d.sort_by(f64::total_cmp);
    let median = if n % 2 == 0 {
        0.5 * (d[n / 2 - 1] + d[n / 2])
    } else {
        d[n / 2]
    };
    Some(1.4826 * median / 20f64.sqrt())
}

/// The beacon map of a simulated scenario: its listed beacons (local coordinates, its x/y/z).
pub fn scenario_map(sc: &Scenario) -> Result<BeaconMap> {
    // The map is the deployment list: unlisted and unconfigured beacons are in the scene,
    // not in the map (nor in the decoder's `--ids`).
    let beacons = sc
        .beacons
        .iter()
        .enumerate()
        .filter(|(_, b)| b.listed && !b.unconfigured)
        .map(|(k, b)| {
            let id = Id::parse(&b.id).map_err(|source| Error::Id {
                what: format!("scenario beacon {k}"),
                id: b.id.clone(),
                source,
            })?;
            Ok(MapBeacon {
                id,
                position: Vector3::from(b.position),
                name: None,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(BeaconMap::new(beacons, None, &MapOptions::default())?)
}

/// The camera of a simulated scenario (pinhole, no distortion, its mount).
pub fn scenario_camera(sc: &Scenario) -> Result<Camera> {
    let c = &sc.camera;
    let [cx, cy] = c.principal_point.unwrap_or([
        (f64::from(c.width) - 1.0) / 2.0,
        (f64::from(c.height) - 1.0) / 2.0,
    ]);
    let m = &c.mount;
    Ok(Camera::new(
        c.width,
        c.height,
        Intrinsics {
            fx: c.focal_px,
            fy: c.focal_px,
            cx,
            cy,
        },
        Distortion::default(),
        Mount {
            translation: Vector3::new(m.forward_m, m.left_m, m.height_m),
            roll: m.roll_deg.to_radians(),
            pitch: m.pitch_deg.to_radians(),
            yaw: m.yaw_deg.to_radians(),
        },
    )?)
}

/// A beacon map as the TOML that `BeaconMap::load` reads (local coordinates).
pub fn map_toml(map: &BeaconMap) -> String {
    let mut s = String::from(
        "# Beacon map of the simulated street (local metres: x east, y north, z up).\n",
    );
    if let Some(f) = map.frame() {
        let o = f.origin();
        let _ = write!(
            s,
            "\n[origin]\nlat_deg = {:?}\nlon_deg = {:?}\nheight_m = {:?}\n",
            o.lat_deg, o.lon_deg, o.height_m
        );
    }
    for b in map.beacons() {
        let _ = write!(
            s,
            "\n[[beacon]]\nid = \"{}\"\nx = {:?}\ny = {:?}\nz = {:?}\n",
            b.id, b.position.x, b.position.y, b.position.z
        );
    }
    s
}

/// What became of the observations of a run.
#[derive(Debug, Default, Clone, Serialize, PartialEq)]
pub struct ObservationStats {
    /// Frames seen.
    pub frames: usize,
    /// Frames with at least one observation.
    pub frames_observed: usize,
    /// Observations in all.
    pub observations: usize,
    /// Used by the filter.
    pub used: usize,
    /// Rejected by the gate or superseded by a better one of the same beacon.
    pub rejected: usize,
    /// Unknown identifier, unusable pixel, or not judged (no estimate yet).
    pub other: usize,
    /// Observations whose true beacon (within the association radius) has another
    /// identifier.
    pub wrong_id: usize,
    /// Of those, the ones the filter used.
    pub wrong_id_used: usize,
    /// Observations on no true beacon (clutter, reflections).
    pub spurious: usize,
    /// Of those, the ones the filter used.
    pub spurious_used: usize,
}

impl ObservationStats {
    /// Counts one frame, checking each observation against the truth.
    pub fn add(&mut self, observations: &[Observation], outcomes: &[Outcome], truth: &TruthFrame) {
        self.frames += 1;
        self.frames_observed += usize::from(!observations.is_empty());
        self.observations += observations.len();
        for (o, outcome) in observations.iter().zip(outcomes) {
            let used = *outcome == Outcome::Used;
            match outcome {
                Outcome::Used => self.used += 1,
                Outcome::Rejected { .. } | Outcome::Superseded => self.rejected += 1,
                _ => self.other += 1,
            }
            match truth.nearest_beacon(o.pixel, ASSOC_RADIUS_PX) {
                None => {
                    self.spurious += 1;
                    self.spurious_used += usize::from(used);
                }
                Some((k, _))
                    if !Id::parse(&truth.beacons[k].id).is_ok_and(|id| id.same_beacon(&o.id)) =>
                {
                    self.wrong_id += 1;
                    self.wrong_id_used += usize::from(used);
                }
                Some(_) => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::truth::{TruthBeacon, TruthVehicle};
    use beacon_sim::rng::SplitMix;
    use beacon_sim::Lighting;

    fn at(t_ns: u64, x: f64, y: f64) -> TruthFrame {
        TruthFrame {
            t_ns,
            vehicle: TruthVehicle { x, y, yaw: 0.0 },
            beacons: vec![TruthBeacon::at("000100110010", [100.0, 100.0], 50.0)],
        }
    }

    #[test]
    fn centroid_scatter_is_the_white_noise_of_the_centroids_not_their_motion() {
        // A beacon accelerating across the image (as one does when the vehicle nears it):
        // without noise the third differences vanish.
        let moving = |k: u64| 400.0 + 3.0 * k as f64 + 0.02 * (k * k) as f64;
        let clean: Vec<(u64, f64, f64)> = (0..60u64)
            .map(|k| (k * 10_000_000, moving(k), 300.0 - 0.5 * moving(k)))
            .collect();
        assert!(centroid_scatter(&clean).unwrap() < 1e-9);
        // With 0.2 px of white noise on each axis the estimate is 0.2 px.
        let mut rng = SplitMix::new(3, 1);
        let noisy: Vec<(u64, f64, f64)> = (0..4000u64)
            .map(|k| {
                let (x, y) = (moving(k), 300.0 - 0.5 * moving(k));
                (
                    k * 10_000_000,
                    x + 0.2 * rng.normal(),
                    y + 0.2 * rng.normal(),
                )
            })
            .collect();
        let estimates: Vec<f64> = noisy
            .chunks(SCATTER_WINDOW)
            .filter_map(centroid_scatter)
            .collect();
        let mean = estimates.iter().sum::<f64>() / estimates.len() as f64;
        assert!((mean - 0.2).abs() < 0.02, "{mean}");
        // Too short a track, or detections with gaps between them: no estimate.
        assert_eq!(centroid_scatter(&clean[..10]), None);
        let gappy: Vec<(u64, f64, f64)> = clean
            .iter()
            .enumerate()
            .filter(|(k, _)| k % 3 != 0)
            .map(|(_, p)| *p)
            .collect();
        assert_eq!(centroid_scatter(&gappy), None);
    }

    #[test]
    fn observation_stats_judge_each_observation_by_the_nearest_true_beacon() {
        let truth = at(0, 0.0, 0.0);
        let b1 = Id::parse("000100110010").unwrap();
        let rotated = Id::parse("001001100100").unwrap();
        let b2 = Id::parse("010100100110").unwrap();
        let obs = [
            Observation::new(rotated, [101.0, 100.0]),
            Observation::new(b2, [99.0, 100.0]),
            Observation::new(b1, [300.0, 100.0]),
        ];
        let outcomes = [
            Outcome::Used,
            Outcome::Rejected { nis: 30.0 },
            Outcome::Used,
        ];
        let mut st = ObservationStats::default();
        st.add(&obs, &outcomes, &truth);
        st.add(&[], &[], &truth);
        assert_eq!(
            st,
            ObservationStats {
                frames: 2,
                frames_observed: 1,
                observations: 3,
                used: 2,
                rejected: 1,
                other: 0,
                wrong_id: 1,
                wrong_id_used: 0,
                spurious: 1,
                spurious_used: 1,
            }
        );
    }

    #[test]
    fn the_street_becomes_a_map_and_a_camera() {
        let sc = Scenario::street(Lighting::Day);
        let map = scenario_map(&sc).unwrap();
        assert_eq!(map.beacons().len(), sc.beacons.len());
        let again = BeaconMap::from_toml_str(&map_toml(&map), &MapOptions::default()).unwrap();
        assert_eq!(again.beacons(), map.beacons());
        let cam = scenario_camera(&sc).unwrap();
        let text = cam.to_toml_string();
        assert!(
            text.contains(&format!("width = {}", sc.camera.width)),
            "{text}"
        );
        Camera::from_toml_str(&text).unwrap();

        let mut bad = sc.clone();
        bad.beacons[2].id = "0101".into();
        let e = scenario_map(&bad).unwrap_err().to_string();
        assert!(
            e.contains("scenario beacon 2") && e.contains("'0101'"),
            "{e}"
        );
    }
}
