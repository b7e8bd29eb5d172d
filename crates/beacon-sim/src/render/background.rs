//! The background through the sensor: sky and ground levels with texture, the noise of
//! every pixel, the fixed patterns.

use super::*;

impl Simulator {
    /// The background geometry of row `y`.
    #[inline(always)]
    pub(super) fn row_geom<'a>(g: &'a FrameGeom, bands: &'a [RowGeom], y: usize) -> &'a RowGeom {
        if bands.is_empty() {
            &g.bg
        } else {
            &bands[(y / ROW_BAND).min(bands.len() - 1)]
        }
    }

    /// Background levels of row `y`, columns `x0..x0 + out.len()`, exactly as the fast path
    /// computes them (the horizon offset is taken at the middle of each 16-column block).
    pub(super) fn background_levels(&self, rg: &RowGeom, y: usize, x0: usize, out: &mut [u8]) {
        let tex = &self.background.texture;
        let mut x = x0;
        let mut rest = out;
        while !rest.is_empty() {
            let block = x & !15;
            let n = (block + 16 - x).min(rest.len());
            let (pq, trow) = self.row_block(rg, y, block, tex);
            let tx0 = (x as i64 + rg.tex_shift).rem_euclid(TEX_SIZE as i64) as usize;
            let (head, tail) = rest.split_at_mut(n);
            for (i, o) in head.iter_mut().enumerate() {
                *o = level_of(pq, trow[(tx0 + i) & (TEX_SIZE - 1)]);
            }
            rest = tail;
            x += n;
        }
    }

    /// Row-profile factor and texture row of the 16-column block starting at `xb` in row `y`.
    #[inline(always)]
    pub(super) fn row_block<'t>(
        &self,
        g: &RowGeom,
        y: usize,
        xb: usize,
        tex: &'t [u8],
    ) -> (u32, &'t [u8; TEX_SIZE]) {
        let x_mid = (xb + 8) as f64;
        let y_rel = (y as f64 - (g.horizon0 + g.horizon_slope * x_mid)).round() as i64;
        let pi =
            (y_rel + i64::from(PROFILE_HALF)).clamp(0, 2 * i64::from(PROFILE_HALF) - 1) as usize;
        let ty = y_rel.rem_euclid(TEX_SIZE as i64) as usize;
        let trow: &[u8; TEX_SIZE] = tex[ty * TEX_SIZE..(ty + 1) * TEX_SIZE]
            .try_into()
            .expect("texture rows are TEX_SIZE long");
        (self.profile_q[pi], trow)
    }

    /// The fast path: every pixel from its background level and 16 hashed bits (four pixels
    /// per 64-bit hash) through the level's quantile table; bins marked exact re-hash for
    /// more bits.
    pub(super) fn render_background(&self, g: &FrameGeom, bands: &[RowGeom], buf: &mut [u8]) {
        if let Some(fpn) = &self.fpn {
            self.render_background_fpn(g, bands, buf, fpn);
            return;
        }
        let w = self.width as usize;
        let frame_seed = hash3(self.seed, g.index as u64, 0xb6, 0);
        let tex = &self.background.texture;
        for (y, row) in buf.chunks_exact_mut(w).enumerate() {
            let row_seed = mix64(frame_seed ^ (y as u64).wrapping_mul(GOLDEN));
            let rg = Self::row_geom(g, bands, y);
            for (c, chunk) in row.chunks_mut(16).enumerate() {
                let x0 = c * 16;
                let (pq, trow) = self.row_block(rg, y, x0, tex);
                let tx0 = (x0 as i64 + rg.tex_shift).rem_euclid(TEX_SIZE as i64) as usize;
                for (q, quad) in chunk.chunks_mut(4).enumerate() {
                    let counter = ((x0 >> 2) + q) as u64;
                    let hsh = wyrand(row_seed, counter);
                    for (k, p) in quad.iter_mut().enumerate() {
                        let level = level_of(pq, trow[(tx0 + q * 4 + k) & (TEX_SIZE - 1)]) as usize;
                        let bin = (hsh >> (16 * k)) as usize & (LUT_SIZE - 1);
                        let v = self.levels.row(level)[bin];
                        *p = if v == EXACT {
                            let more = wyrand(row_seed ^ 0x5bd1_e995, counter * 4 + k as u64);
                            self.levels.sample_exact(level, bin, more as u32)
                        } else {
                            v
                        };
                    }
                }
            }
        }
    }

    /// The fast path for a sensor with fixed patterns: the same random bits per pixel as
    /// [`Simulator::render_background`], each pixel's level scaled by its response factor
    /// and drawn from the tables of its dark offset.
    pub(super) fn render_background_fpn(
        &self,
        g: &FrameGeom,
        bands: &[RowGeom],
        buf: &mut [u8],
        fpn: &FixedPattern,
    ) {
        let w = self.width as usize;
        let frame_seed = hash3(self.seed, g.index as u64, 0xb6, 0);
        let tex = &self.background.texture;
        for (y, row) in buf.chunks_exact_mut(w).enumerate() {
            let row_seed = mix64(frame_seed ^ (y as u64).wrapping_mul(GOLDEN));
            let rg = Self::row_geom(g, bands, y);
            let gains = fpn.gains(y * w, w);
            let offsets = fpn.offsets(y * w, w);
            for (c, chunk) in row.chunks_mut(16).enumerate() {
                let x0 = c * 16;
                let (pq, trow) = self.row_block(rg, y, x0, tex);
                let tx0 = (x0 as i64 + rg.tex_shift).rem_euclid(TEX_SIZE as i64) as usize;
                for (q, quad) in chunk.chunks_mut(4).enumerate() {
                    let counter = ((x0 >> 2) + q) as u64;
                    let hsh = wyrand(row_seed, counter);
                    for (k, p) in quad.iter_mut().enumerate() {
                        let x = x0 + q * 4 + k;
                        let t = u64::from(trow[(tx0 + q * 4 + k) & (TEX_SIZE - 1)]);
                        let level = match gains {
                            Some(gs) => {
                                ((u64::from(pq) * t * u64::from(gs[x]) + (1 << 30)) >> 31) as usize
                            }
                            None => level_of(pq, t as u8) as usize,
                        };
                        let offset = offsets.map_or(0, |o| i32::from(o[x]));
                        *p = fpn.sample16(
                            &self.levels,
                            level,
                            offset,
                            (hsh >> (16 * k)) as usize,
                            || wyrand(row_seed ^ 0x5bd1_e995, counter * 4 + k as u64) as u32,
                        );
                    }
                }
            }
        }
    }
}

/// Background level from the row-profile factor and a texture value.
#[inline(always)]
pub(super) fn level_of(profile_q: u32, tex: u8) -> u8 {
    ((profile_q * u32::from(tex) + 32768) >> 16).min(LEVELS as u32 - 1) as u8
}

/// wyrand at counter `n` of stream `seed`: one 64x64->128 multiply.
#[inline(always)]
pub(super) fn wyrand(seed: u64, n: u64) -> u64 {
    let s = seed.wrapping_add(n.wrapping_mul(0xa076_1d64_78bd_642f));
    let r = u128::from(s) * u128::from(s ^ 0xe703_7ed1_a0b4_28db);
    (r as u64) ^ ((r >> 64) as u64)
}
