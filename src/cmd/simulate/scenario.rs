//! The scenario `irbeacon simulate` renders: a preset, a stress case or a TOML file, with the
//! command line's camera and defect options applied.

use std::io::Write;

use anyhow::{bail, Context, Result};
use beacon_sim::scenario::{DefectConfig, DefectKind, DistortionConfig};
use beacon_sim::{stress, Lighting, Scenario};

use super::{Args, Preset};

fn hot_pixel(arg: &str) -> Result<DefectConfig> {
    let parts: Vec<&str> = arg.split(',').map(str::trim).collect();
    let bad = || anyhow::anyhow!("--hot-pixel {arg}: expected X,Y,DN (column, row, 0..=255 DN)");
    let [x, y, dn] = parts[..] else {
        return Err(bad());
    };
    let (x, y): (i64, i64) = (x.parse().map_err(|_| bad())?, y.parse().map_err(|_| bad())?);
    let dn: f64 = dn.parse().map_err(|_| bad())?;
    Ok(DefectConfig {
        kind: DefectKind::Hot,
        level_dn: dn,
        pixel: Some([x, y]),
        near_beacon: None,
        offset_px: [0.0; 2],
    })
}

/// Applies the camera and defect options to the scenario.
fn apply_options(a: &Args, sc: &mut Scenario) -> Result<()> {
    let cam = &mut sc.camera;
    if let Some(f) = a.fps {
        cam.fps = f;
    }
    if let Some(e) = a.exposure_us {
        cam.exposure_us = e;
    }
    if let Some(l) = a.line_time_us {
        cam.line_time_us = l;
    }
    cam.motion_blur |= a.motion_blur;
    if let Some(arg) = &a.distortion {
        let d: Vec<f64> = arg
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .ok()
            .filter(|d: &Vec<f64>| (4..=5).contains(&d.len()))
            .ok_or_else(|| {
                anyhow::anyhow!("--distortion {arg}: expected k1,k2,p1,p2 or k1,k2,p1,p2,k3")
            })?;
        cam.distortion = DistortionConfig {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d.get(4).copied().unwrap_or(0.0),
        };
    }
    for h in &a.hot_pixel {
        sc.sensor.defects.push(hot_pixel(h)?);
    }
    Ok(())
}

pub(super) fn list_stress(out: &mut dyn Write) -> Result<()> {
    for c in stress::cases() {
        writeln!(
            out,
            "{}
    {}
    --ids {}",
            c.name,
            c.description,
            c.ids.join(",")
        )?;
        if c.bit_period_ms != 70.0 {
            writeln!(out, "    --bit-period {}", c.bit_period_ms)?;
        }
    }
    Ok(())
}

pub(super) fn build_scenario(a: &Args) -> Result<Scenario> {
    let lighting = if a.night {
        Lighting::Night
    } else {
        Lighting::Day
    };
    if let Some(s) = a.seconds {
        if !(s.is_finite() && s > 0.0) {
            bail!("--seconds {s}: must be a positive number of seconds");
        }
    }
    if a.distance.is_some() && a.preset != Some(Preset::Standstill) {
        bail!("--distance applies to the standstill preset only");
    }
    if let Some(name) = &a.stress {
        if a.night {
            bail!("--night applies to presets only; stress case {name} sets its own lighting");
        }
        let Some(case) = stress::case_named(name) else {
            let names: Vec<String> = stress::cases().into_iter().map(|c| c.name).collect();
            bail!(
                "--stress {name}: no such stress case (there are: {})",
                names.join(", ")
            );
        };
        let mut sc = case.scenario;
        if let Some(s) = a.seconds {
            sc.duration_s = s;
        }
        apply_options(a, &mut sc)?;
        return Ok(sc);
    }
    let mut sc = match (&a.scenario, a.preset) {
        (Some(path), _) => {
            if a.night {
                bail!(
                    "--night applies to presets only; set the scene in {}",
                    path.display()
                );
            }
            let text = crate::cmd::read_side_file(path, "scenario", crate::cmd::MAX_SCENARIO_BYTES)?;
            Scenario::from_toml_str(&text)
                .with_context(|| format!("scenario {} is invalid", path.display()))?
        }
        (None, Some(Preset::Standstill)) => {
            let d = a.distance.unwrap_or(40.0);
            if !(d.is_finite() && d > 0.0) {
                bail!("--distance {d}: must be a positive number of metres");
            }
            Scenario::standstill(d, a.seconds.unwrap_or(10.0), lighting)
        }
        (None, Some(Preset::Drive)) => Scenario::drive(lighting),
        (None, Some(Preset::Street)) => Scenario::street(lighting),
        (None, Some(Preset::StreetHard)) => Scenario::street_hard(lighting),
        (None, None) => bail!(
            "give a preset (standstill, drive, street, street-hard), --scenario FILE or --stress NAME"
        ),
    };
    if let Some(s) = a.seconds {
        sc.duration_s = s;
    }
    apply_options(a, &mut sc)?;
    Ok(sc)
}
