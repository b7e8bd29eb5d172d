//! Drawing the collected items: clusters of sources through the PSF, surfaces, blooming and
//! the sensor's quantisation of every pixel they touch.

use super::day_clutter::add_sign;
use super::*;

impl Simulator {
    /// Merges overlapping item boxes, accumulates every source's mean electrons over its
    /// cluster on top of the background, and samples the sensor exactly there.
    pub(super) fn render_items(
        &self,
        g: &FrameGeom,
        buf: &mut [u8],
        truth: &mut FrameTruth,
        scratch: &mut Scratch,
    ) {
        let Scratch {
            items,
            points,
            clusters,
            acc,
            tmp,
            levels,
            bands,
            boxes: _,
            carry,
            surfaces: _,
        } = scratch;
        clusters.clear();
        for it in items.iter() {
            let mut r = it.rect;
            loop {
                let mut merged = false;
                let mut j = 0;
                while j < clusters.len() {
                    if clusters[j].touches(r) {
                        r = r.union(clusters.swap_remove(j));
                        merged = true;
                    } else {
                        j += 1;
                    }
                }
                if !merged {
                    break;
                }
            }
            clusters.push(r);
        }
        let w = self.width as usize;
        let frame_seed = hash3(self.seed, g.index as u64, 0xc1, 0);
        for cl in clusters.iter() {
            let (cw, ch) = (cl.width(), cl.height());
            acc.clear();
            acc.resize(cw * ch, 0.0);
            levels.clear();
            levels.resize(cw, 0);
            for (j, row) in acc.chunks_exact_mut(cw).enumerate() {
                let y = cl.y0 as usize + j;
                self.background_levels(Self::row_geom(g, bands, y), y, cl.x0 as usize, levels);
                for (a, &l) in row.iter_mut().zip(levels.iter()) {
                    *a = (f64::from(l) * self.levels.step_e) as f32;
                }
            }
            // Surfaces (signs, crowns) replace the background first, farthest first (the
            // order they were pushed in); light is added on top.
            for it in items
                .iter()
                .filter(|it| it.kind.is_surface() && cl.contains(it.rect))
            {
                match it.kind {
                    Kind::Sign { corners, e } => add_sign(&corners, e, it.rect, *cl, acc),
                    Kind::Tree(tv) => self.add_tree(&tv, it.rect, *cl, acc),
                    _ => {}
                }
            }
            for it in items
                .iter()
                .filter(|it| !it.kind.is_surface() && cl.contains(it.rect))
            {
                match it.kind {
                    Kind::Points { start, len } => {
                        for p in &points[start..start + len] {
                            self.psf.add(p, it.rect, *cl, acc, tmp);
                        }
                    }
                    Kind::Ellipse(e) => add_ellipse(&e, it.rect, *cl, acc),
                    Kind::Sun(s) => add_sun(&s, it.rect, *cl, acc),
                    Kind::Sign { .. } | Kind::Tree(_) => {}
                }
            }
            if self.blooming > 0.0 {
                bloom(
                    acc,
                    cw,
                    self.sensor.full_well as f32,
                    self.blooming as f32,
                    carry,
                );
            }
            for it in items.iter().filter(|it| cl.contains(it.rect)) {
                if let Some(k) = it.beacon {
                    let r = it.rect;
                    let mut peak = 0.0f32;
                    for y in r.y0..r.y1 {
                        let row = (y - cl.y0) as usize * cw;
                        for x in r.x0..r.x1 {
                            peak = peak.max(acc[row + (x - cl.x0) as usize]);
                        }
                    }
                    let bt = &mut truth.beacons[k];
                    bt.peak_dn = bt.peak_dn.max(self.sensor.mean_dn(f64::from(peak)));
                }
            }
            for (j, row) in acc.chunks_exact(cw).enumerate() {
                let y = cl.y0 as usize + j;
                let out = &mut buf[y * w + cl.x0 as usize..y * w + cl.x0 as usize + cw];
                for (i, (&a, o)) in row.iter().zip(out.iter_mut()).enumerate() {
                    let idx = (y * w + cl.x0 as usize + i) as u64;
                    let hsh = mix64(frame_seed ^ idx.wrapping_mul(GOLDEN));
                    let mean = f64::from(a);
                    *o = match &self.fpn {
                        None => {
                            if mean < self.levels.top_e() {
                                self.levels.sample(self.levels.level_of(mean), hsh as u32)
                            } else {
                                self.sensor.sample(mean, hsh, &self.normals)
                            }
                        }
                        Some(fpn) => {
                            let mean = mean * fpn.gain(idx as usize);
                            let offset = fpn.offset(idx as usize);
                            if mean < self.levels.top_e() {
                                fpn.sample16(
                                    &self.levels,
                                    self.levels.level_of(mean),
                                    offset,
                                    hsh as usize,
                                    || (hsh >> 32) as u32,
                                )
                            } else {
                                let off =
                                    f64::from(offset) / f64::from(crate::sensor::OFFSET_STEPS);
                                self.sensor.sample_offset(mean, hsh, &self.normals, off)
                            }
                        }
                    };
                }
            }
        }
    }
}

/// Blooming over a cluster's mean electrons (`acc`, rows of `cw`): of each pixel's charge
/// above the full well, the share `share` spills along its column, half up and half down,
/// filling the neighbours to the full well in turn; the rest is drained. `carry` is scratch.
pub(super) fn bloom(acc: &mut [f32], cw: usize, full: f32, share: f32, carry: &mut Vec<f32>) {
    carry.clear();
    carry.resize(acc.len(), 0.0);
    let mut any = false;
    for (a, c) in acc.iter_mut().zip(carry.iter_mut()) {
        if *a > full {
            *c = (*a - full) * share * 0.5;
            *a = full;
            any = true;
        }
    }
    if !any {
        return;
    }
    let rows = acc.len() / cw;
    for x in 0..cw {
        let mut down = 0.0f32;
        for y in 0..rows {
            let i = y * cw + x;
            let put = down.min((full - acc[i]).max(0.0));
            acc[i] += put;
            down += carry[i] - put;
        }
        let mut up = 0.0f32;
        for y in (0..rows).rev() {
            let i = y * cw + x;
            let put = up.min((full - acc[i]).max(0.0));
            acc[i] += put;
            up += carry[i] - put;
        }
    }
}

pub(super) fn add_ellipse(e: &Ellipse, own: Rect, cl: Rect, acc: &mut [f32]) {
    let cw = cl.width();
    let (ia, ib) = (1.0 / e.a, 1.0 / e.b);
    for y in own.y0..own.y1 {
        let row = (y - cl.y0) as usize * cw;
        let dy = f64::from(y) - e.v;
        for x in own.x0..own.x1 {
            let dx = f64::from(x) - e.u;
            let p = (dx * e.cos + dy * e.sin) * ia;
            let q = (-dx * e.sin + dy * e.cos) * ib;
            let s = (p * p + q * q).sqrt();
            let lo = 1.0 - e.edge;
            let z = ((s - lo) / (2.0 * e.edge)).clamp(0.0, 1.0);
            let fall = 1.0 - z * z * (3.0 - 2.0 * z);
            if fall > 0.0 {
                acc[row + (x - cl.x0) as usize] += (e.peak_e * fall) as f32;
            }
        }
    }
}

pub(super) fn add_sun(s: &SunSpot, own: Rect, cl: Rect, acc: &mut [f32]) {
    let cw = cl.width();
    let inv_l = 1.0 / s.glare_px;
    for y in own.y0..own.y1 {
        let row = (y - cl.y0) as usize * cw;
        let dy = f64::from(y) - s.v;
        for x in own.x0..own.x1 {
            let dx = f64::from(x) - s.u;
            let r = (dx * dx + dy * dy).sqrt();
            let cover = (s.disc_px + 0.5 - r).clamp(0.0, 1.0);
            let glare = if r > s.disc_px {
                s.glare_e * (-(r - s.disc_px) * inv_l).exp()
            } else {
                s.glare_e
            };
            let e = cover * s.disc_e + glare;
            if e > SUN_CUTOFF_E {
                acc[row + (x - cl.x0) as usize] += e as f32;
            }
        }
    }
}
