//! Writing what `irbeacon simulate` renders: the capture (frames, ground truth and the other
//! sensors' messages, rendered on the pool while the previous batch is written) and the
//! calibration and mount side files.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use beacon_capture::{CaptureWriter, Compression, WriterOptions};
use beacon_eval::sensors::SimSensorMessages;
use beacon_sim::sensors::SensorTruth;
use beacon_sim::{FrameTruth, Simulator};
use rayon::prelude::*;

use super::{Args, CompressionArg};

/// Writes `--calibration` (ROS camera YAML) and `--mount-file` (mount TOML) where asked.
pub(super) fn write_side_files(a: &Args, sim: &Simulator) -> Result<()> {
    if let Some(path) = &a.calibration {
        crate::cmd::output::write_atomic(
            path,
            sim.calibration().to_ros_yaml("irbeacon").as_bytes(),
        )
        .with_context(|| format!("cannot write the calibration {}", path.display()))?;
    }
    if let Some(path) = &a.mount_file {
        let m = &sim.calibration().mount;
        let text = format!(
            "# Camera mounting on the vehicle (x forward, y left, z up; pitch positive down, yaw \
             positive left).\ntranslation = [{:?}, {:?}, {:?}]\nroll_deg = {:?}\npitch_deg = {:?}\n\
             yaw_deg = {:?}\n",
            m.forward_m, m.left_m, m.height_m, m.roll_deg, m.pitch_deg, m.yaw_deg
        );
        crate::cmd::output::write_atomic(path, text.as_bytes())
            .with_context(|| format!("cannot write the mount file {}", path.display()))?;
    }
    Ok(())
}

/// Renders every frame of `sim` into the capture `output`, with the other sensors' messages
/// when `with_sensors`, and says on standard error what was written.
pub(super) fn write_capture(
    sim: &Simulator,
    output: &Path,
    compression: CompressionArg,
    with_sensors: bool,
    name: &str,
) -> Result<()> {
    let compression = match compression {
        CompressionArg::None => Compression::None,
        CompressionArg::Lz4 => Compression::Lz4,
        CompressionArg::Zstd => Compression::Zstd,
    };
    let opts = WriterOptions {
        compression,
        ..WriterOptions::default()
    };
    let mut writer = CaptureWriter::create(output, &opts)
        .with_context(|| format!("cannot create {}", output.display()))?;
    let (w, h) = (sim.width(), sim.height());
    let n = sim.frame_count();
    let bar = indicatif::ProgressBar::new(n as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:30}] {pos}/{len} frames ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message("simulate");
    let started = Instant::now();
    // Two sets of buffers: one batch renders on the pool while the previous one is written in
    // order; buffers are reused.
    let batch = (2 * rayon::current_num_threads()).max(2);
    type Slot = (Vec<u8>, FrameTruth, SensorTruth);
    let new_set = || -> Vec<Slot> {
        (0..batch)
            .map(|_| {
                (
                    vec![0u8; w as usize * h as usize],
                    FrameTruth::default(),
                    SensorTruth::default(),
                )
            })
            .collect()
    };
    let (mut ready, mut spare) = (new_set(), new_set());
    let render = |start: usize, set: &mut Vec<Slot>| -> usize {
        let count = batch.min(n.saturating_sub(start));
        set[..count]
            .par_iter_mut()
            .enumerate()
            .for_each(|(j, (buf, truth, sensors))| {
                *truth = sim.render(start + j, buf);
                if with_sensors {
                    sim.sensors_into(start + j, sensors);
                }
            });
        count
    };
    let calibration = sim.calibration();
    let mut messages = SimSensorMessages::new();
    let mut sensor_messages = 0usize;
    let mut json = String::new();
    let mut written = 0usize;
    let mut count = render(0, &mut ready);
    while count > 0 {
        let next_start = written + count;
        let (next_count, result) = rayon::join(
            || render(next_start, &mut spare),
            || -> Result<(), beacon_eval::Error> {
                for (buf, truth, sensors) in &ready[..count] {
                    writer.write_frame(truth.t_ns, w, h, w, buf)?;
                    json.clear();
                    json.push_str(&serde_json::to_string(truth).expect("ground truth serialises"));
                    writer.write_ground_truth(truth.t_ns, &json)?;
                    if with_sensors {
                        sensor_messages +=
                            messages.write_frame(&mut writer, truth.t_ns, &calibration, sensors)?;
                    }
                }
                Ok(())
            },
        );
        if let Err(e) = result {
            bar.abandon();
            // Keep what was written readable before reporting the error.
            let _ = writer.finish();
            return Err(e).with_context(|| {
                format!(
                    "cannot write frames from {written} on to {}",
                    output.display()
                )
            });
        }
        written += count;
        bar.inc(count as u64);
        std::mem::swap(&mut ready, &mut spare);
        count = next_count;
    }
    writer
        .finish()
        .with_context(|| format!("cannot finish {}", output.display()))?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let size = std::fs::metadata(output).map(|m| m.len()).unwrap_or(0);
    let sensors = if with_sensors {
        format!(" and {sensor_messages} odometry, IMU, GNSS and camera-info messages")
    } else {
        String::new()
    };
    note!(
        "{name}: {written} frames {w}x{h} ({:.2} s simulated){sensors} written to {} ({:.1} MB) in {secs:.1} s ({:.0} frames/s)",
        written as f64 / sim.scenario().camera.fps,
        output.display(),
        size as f64 / 1e6,
        written as f64 / secs.max(1e-9),
    );
    Ok(())
}
