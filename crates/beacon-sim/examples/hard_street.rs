//! What the hard street does to each beacon: time in view, time occluded while in the image
//! within 110 m, the longest such occlusion, and the clock error, from the ground truth.
//!
//! `cargo run --release -p beacon-sim --example hard_street -- [night] [STEP]` (every STEP-th
//! frame, default 5).

use beacon_sim::{Lighting, Scenario, Simulator};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let lighting = if args.iter().any(|a| a == "night") {
        Lighting::Night
    } else {
        Lighting::Day
    };
    let step: usize = args.iter().find_map(|a| a.parse().ok()).unwrap_or(5).max(1);
    let sc = Scenario::street_hard(lighting);
    let sim = Simulator::new(sc.clone(), 1).expect("the preset is valid");
    let mut img = vec![0u8; sim.width() as usize * sim.height() as usize];
    let n = sc.beacons.len();
    let (mut in_view, mut occluded, mut run, mut longest) = (
        vec![0usize; n],
        vec![0usize; n],
        vec![0usize; n],
        vec![0usize; n],
    );
    for i in (0..sim.frame_count()).step_by(step) {
        let t = sim.render(i, &mut img);
        for b in &t.beacons {
            let k = b.index;
            in_view[k] += usize::from(b.in_view && b.peak_dn > 8.0);
            if b.occluded && b.pixel.is_some() && b.distance_m <= 110.0 {
                occluded[k] += 1;
                run[k] += 1;
                longest[k] = longest[k].max(run[k]);
            } else {
                run[k] = 0;
            }
        }
    }
    let dt = step as f64 / sc.camera.fps;
    println!("street-hard, {lighting:?}, every {step}th frame ({dt} s)");
    println!(
        "| beacon | id | listed | clock % | in view s | occluded within 110 m s | longest s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for (k, b) in sc.beacons.iter().enumerate() {
        let id = if b.unconfigured {
            "unconfigured"
        } else {
            &b.id
        };
        println!(
            "| {k} | {id} | {} | {:+.1} | {:.1} | {:.1} | {:.1} |",
            b.listed && !b.unconfigured,
            b.clock_offset_pct + b.clock_ppm * 1e-4,
            in_view[k] as f64 * dt,
            occluded[k] as f64 * dt,
            longest[k] as f64 * dt,
        );
    }
    let hidden = occluded.iter().filter(|&&o| o > 0).count();
    println!("{hidden} of {n} beacons occluded at least once within 110 m while in the image");
}
