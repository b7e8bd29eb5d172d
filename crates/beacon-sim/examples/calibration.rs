//! Measures the default calibration: peak DN, blob size and detection/orientation rates of a
//! beacon at standstill by distance, and the background by day and night.
//!
//! `cargo run --release -p beacon-sim --example calibration [-- FRAMES]`
//!
//! "Blob" is the 8-connected component of pixels above the paper's threshold (`pixel > 5`)
//! nearest to the true centre; "orient ok" is the share of frames whose grey-level patch over
//! the blob's bounding box has `mu11` of the sign of the bit shown (as the paper decodes).

use beacon_sim::{Lighting, Scenario, Simulator};

const THRESHOLD: u8 = 5;

struct Blob {
    area: usize,
    bbox: (usize, usize, usize, usize),
}

/// The 8-connected component above the threshold containing the brightest pixel within 3 px
/// of `(u, v)`.
fn blob_at(img: &[u8], w: usize, h: usize, u: f64, v: f64) -> Option<Blob> {
    let (cu, cv) = (u.round() as i64, v.round() as i64);
    let mut best: Option<(u8, usize, usize)> = None;
    for y in (cv - 3).max(0)..=(cv + 3).min(h as i64 - 1) {
        for x in (cu - 3).max(0)..=(cu + 3).min(w as i64 - 1) {
            let p = img[y as usize * w + x as usize];
            if p > THRESHOLD && best.is_none_or(|b| p > b.0) {
                best = Some((p, x as usize, y as usize));
            }
        }
    }
    let (_, sx, sy) = best?;
    let mut stack = vec![(sx, sy)];
    let mut seen = std::collections::HashSet::new();
    seen.insert((sx, sy));
    let (mut x0, mut y0, mut x1, mut y1) = (sx, sy, sx, sy);
    while let Some((x, y)) = stack.pop() {
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let (nx, ny) = (nx as usize, ny as usize);
                if img[ny * w + nx] > THRESHOLD && seen.insert((nx, ny)) {
                    stack.push((nx, ny));
                }
            }
        }
    }
    Some(Blob {
        area: seen.len(),
        bbox: (x0, y0, x1, y1),
    })
}

/// `mu11` of the grey levels over a box.
fn mu11(img: &[u8], w: usize, (x0, y0, x1, y1): (usize, usize, usize, usize)) -> f64 {
    let (mut m, mut mx, mut my, mut mxy) = (0.0, 0.0, 0.0, 0.0);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let p = f64::from(img[y * w + x]);
            m += p;
            mx += p * x as f64;
            my += p * y as f64;
            mxy += p * (x * y) as f64;
        }
    }
    if m == 0.0 {
        0.0
    } else {
        mxy - mx * my / m
    }
}

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200);
    let seconds = frames as f64 / 100.0;
    println!("beacon at standstill, {frames} frames per row (pixel > {THRESHOLD})\n");
    println!(
        "| lighting | distance m | peak DN mean (min-max) | truth peak DN | blob px mean | detected | bbox >= 3 px | orient ok |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for lighting in [Lighting::Day, Lighting::Night] {
        for d in [20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 150.0] {
            let sim = Simulator::new(Scenario::standstill(d, seconds, lighting), 1).unwrap();
            let (w, h) = (sim.width() as usize, sim.height() as usize);
            let mut img = vec![0u8; w * h];
            let (mut peak_sum, mut peak_min, mut peak_max, mut truth_peak) = (0.0, 255u8, 0u8, 0.0);
            let (mut area_sum, mut detected, mut big, mut orient_ok) =
                (0usize, 0usize, 0usize, 0usize);
            for i in 0..sim.frame_count() {
                let t = sim.render(i, &mut img);
                let b = &t.beacons[0];
                let [u, v] = b.pixel.expect("standstill beacon is in view");
                truth_peak += b.peak_dn;
                let (cu, cv) = (u.round() as usize, v.round() as usize);
                let mut pk = 0u8;
                for y in cv - 4..=cv + 4 {
                    for x in cu - 4..=cu + 4 {
                        pk = pk.max(img[y * w + x]);
                    }
                }
                peak_sum += f64::from(pk);
                peak_min = peak_min.min(pk);
                peak_max = peak_max.max(pk);
                if let Some(blob) = blob_at(&img, w, h, u, v) {
                    detected += 1;
                    area_sum += blob.area;
                    let (x0, y0, x1, y1) = blob.bbox;
                    if (x1 - x0 + 1) * (y1 - y0 + 1) >= 3 {
                        big += 1;
                        let m = mu11(&img, w, blob.bbox);
                        if (m > 0.0) == (b.bit == Some(1)) && m != 0.0 {
                            orient_ok += 1;
                        }
                    }
                }
            }
            let n = sim.frame_count() as f64;
            println!(
                "| {:?} | {d} | {:.1} ({peak_min}-{peak_max}) | {:.1} | {:.1} | {:.0} % | {:.0} % | {:.0} % |",
                lighting,
                peak_sum / n,
                truth_peak / n,
                if detected > 0 { area_sum as f64 / detected as f64 } else { 0.0 },
                100.0 * detected as f64 / n,
                100.0 * big as f64 / n,
                100.0 * orient_ok as f64 / n,
            );
        }
    }
    println!(
        "\nbackground (drive preset, first 50 frames, whole image; \"plain\": sun, glints, lamps,"
    );
    println!("headlights and hot pixels off; noise: standard deviation of the bottom 100 rows)\n");
    println!("| lighting | scene | mean DN | median DN | noise DN | share of pixels > 5 | pixels > 5 per frame |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for lighting in [Lighting::Day, Lighting::Night] {
        for plain in [false, true] {
            let mut sc = Scenario::drive(lighting);
            if plain {
                sc.scene.sun = None;
                sc.scene.glints.static_count = 0;
                sc.scene.glints.moving_count = 0;
                sc.scene.street_lamps = None;
                sc.scene.headlights.count = 0;
                sc.sensor.hot_pixel_fraction = 0.0;
            }
            let sim = Simulator::new(sc, 1).unwrap();
            let (w, h) = (sim.width() as usize, sim.height() as usize);
            let mut img = vec![0u8; w * h];
            let mut hist = [0u64; 256];
            let (mut s1, mut s2, mut sn) = (0.0, 0.0, 0.0);
            let nf = 50;
            for i in 0..nf {
                sim.render(i, &mut img);
                for &p in &img {
                    hist[p as usize] += 1;
                }
                for &p in &img[(h - 100) * w..] {
                    let p = f64::from(p);
                    s1 += p;
                    s2 += p * p;
                    sn += 1.0;
                }
            }
            let total: u64 = hist.iter().sum();
            let mean = hist
                .iter()
                .enumerate()
                .map(|(v, &c)| v as f64 * c as f64)
                .sum::<f64>()
                / total as f64;
            let mut acc = 0;
            let median = hist.iter().position(|&c| {
                acc += c;
                acc * 2 >= total
            });
            let above: u64 = hist[THRESHOLD as usize + 1..].iter().sum();
            let noise = (s2 / sn - (s1 / sn) * (s1 / sn)).sqrt();
            println!(
                "| {lighting:?} | {} | {mean:.2} | {} | {noise:.2} | {:.4} % | {:.0} |",
                if plain { "plain" } else { "full" },
                median.unwrap_or(0),
                100.0 * above as f64 / total as f64,
                above as f64 / nf as f64
            );
        }
    }
}
