//! The camera of `irbeacon localize`: a camera file, a mount file, or the capture's camera info.

use anyhow::{bail, Context, Result};
use beacon_capture::messages::CameraInfo;
use beacon_capture::ros::read_messages;
use beacon_capture::{McapCapture, DEFAULT_CAMERA_INFO_TOPIC};
use beacon_eval::sensors::TopicChoice;
use beacon_localize::{Camera, Mount};

use super::Args;

pub(super) fn mount_of(a: &Args) -> Result<Option<Mount>> {
    if let Some(p) = &a.mount {
        return Mount::load(p)
            .map(Some)
            .with_context(|| format!("in mount file {}", p.display()));
    }
    let Some(arg) = &a.mount_pose else {
        return Ok(None);
    };
    let v: Vec<f64> = arg
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 6)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--mount-pose {arg}: expected six numbers X,Y,Z,ROLL,PITCH,YAW (metres, degrees)"
            )
        })?;
    Ok(Some(
        Mount::from_values([v[0], v[1], v[2], v[3], v[4], v[5]])
            .with_context(|| format!("--mount-pose {arg}"))?,
    ))
}

/// The camera of --camera FILE (and the file's name), if given.
pub(super) fn camera_file(a: &Args, mount: Option<Mount>) -> Result<Option<(Camera, String)>> {
    let Some(path) = &a.camera else {
        return Ok(None);
    };
    if a.camera_info_topic.is_some() {
        bail!("--camera-info-topic applies only without --camera");
    }
    let c = Camera::load_any(path, mount)
        .with_context(|| format!("in camera file {}", path.display()))?;
    Ok(Some((c, path.display().to_string())))
}

/// The camera of the capture's CameraInfo channel (and where it came from, in words).
pub(super) fn camera_info(
    a: &Args,
    cap: Option<&McapCapture>,
    mount: Option<Mount>,
) -> Result<(Camera, String)> {
    let Some(cap) = cap else {
        bail!("a frame folder has no camera-info channel: give --camera FILE");
    };
    let topic = TopicChoice::from_option(a.camera_info_topic.as_deref())
        .resolve::<CameraInfo>(cap, DEFAULT_CAMERA_INFO_TOPIC)?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{} has no sensor_msgs/msg/CameraInfo channel: give --camera FILE",
                a.capture.display()
            )
        })?;
    let Some(mount) = mount else {
        bail!(
            "the camera info on {topic} has no mounting on the vehicle: give --mount FILE \
             or --mount-pose X,Y,Z,ROLL,PITCH,YAW"
        );
    };
    let info = read_messages::<CameraInfo>(cap, &topic)?;
    let first = info
        .first()
        .ok_or_else(|| anyhow::anyhow!("{topic} holds no camera info message"))?;
    let m = &first.msg;
    let same = |i: &CameraInfo| {
        (i.width, i.height, i.k, &i.distortion_model, &i.d)
            == (m.width, m.height, m.k, &m.distortion_model, &m.d)
    };
    if !info.iter().all(|i| same(&i.msg)) {
        note!("note: the camera info on {topic} changes during the capture; the first is used");
    }
    let c = Camera::from_calibration(m.width, m.height, &m.k, &m.distortion_model, &m.d, mount)
        .with_context(|| format!("in the camera info on {topic} at {} ns", first.t_ns))?;
    Ok((c, format!("{topic} ({})", a.capture.display())))
}
