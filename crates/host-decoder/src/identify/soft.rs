//! The soft-value channel: how likely a slot's soft value is under each bit it may show.
//!
//! A slot's soft value `x` (its mean anisotropy over the track's typical magnitude, so that a
//! clean slot is near `+1` for bit 1 and `-1` for bit 0) is modelled as `x = s + tau * t`, with
//! `s = ±1` the bit and `t` Student-t noise of `nu` degrees of freedom. Neither the scale `tau`
//! nor the tails `nu` are assumed: both are integrated out over a grid, `tau` log-uniform from
//! [`TAU_MIN`] to [`TAU_MAX`] (nothing assumed about its order of magnitude), `nu` uniform over
//! Cauchy (1), heavy (3) and near-Gaussian (30) tails. So the data say how noisy the track is
//! and how often it shows a confident wrong value: clean, tightly clustered values make a
//! clearly shown bit very unlikely to be wrong (and a beacon can be named after fewer bits),
//! while one confident outlier moves the weight to the heavy tails, where a wrong bit is
//! cheap and the decision waits for more bits.
//!
//! Per node `(nu, tau)` and per phase and bit, the log-likelihoods of the slots add up: a
//! sufficient statistic for every word hypothesis at that node, as the counts are for the
//! binary channel.

use std::sync::OnceLock;

/// Tail parameters `nu` and the log of the Student-t normalising constant,
/// `ln Γ((nu + 1) / 2) - ln Γ(nu / 2) - ln(nu π) / 2` (checked by a unit test).
const TAILS: [(f64, f64); 3] = [
    (1.0, -1.144_729_885_849_400_4),
    (3.0, -1.000_888_849_623_509_5),
    (30.0, -0.927_270_325_378_851_5),
];
/// Scale grid: log-spaced, a factor of about 1.21 between nodes (narrower than the width of
/// the likelihood in `ln tau` for the few dozen slots a decision rests on).
const SCALES: usize = 25;
/// Smallest noise scale considered, relative to the typical magnitude: 2 %, the scatter of a
/// slot averaged over several frames of a bright, steady blob.
pub(crate) const TAU_MIN: f64 = 0.02;
/// Largest: a scale of 2 leaves a slot's value almost no information about its bit.
pub(crate) const TAU_MAX: f64 = 2.0;
/// Nodes of the channel grid.
pub(crate) const NODES: usize = TAILS.len() * SCALES;
/// Identifier phases kept (the longest identifier).
const PHASES: usize = 16;

/// The grid: each node's `nu`, `tau` and the log normalising constant of its density.
#[derive(Debug)]
pub(crate) struct Channel {
    nu: [f64; NODES],
    inv_tau: [f64; NODES],
    ln_norm: [f64; NODES],
    /// Log prior weight of one node (uniform over the grid).
    pub(crate) ln_prior: f64,
}

impl Channel {
    fn new() -> Channel {
        let mut c = Channel {
            nu: [0.0; NODES],
            inv_tau: [0.0; NODES],
            ln_norm: [0.0; NODES],
            ln_prior: -(NODES as f64).ln(),
        };
        let step = (TAU_MAX / TAU_MIN).ln() / (SCALES - 1) as f64;
        for (t, &(nu, ln_c)) in TAILS.iter().enumerate() {
            for k in 0..SCALES {
                let n = t * SCALES + k;
                let tau = TAU_MIN * (step * k as f64).exp();
                c.nu[n] = nu;
                c.inv_tau[n] = 1.0 / tau;
                c.ln_norm[n] = ln_c - tau.ln();
            }
        }
        c
    }

    /// The shared grid.
    pub(crate) fn get() -> &'static Channel {
        static CHANNEL: OnceLock<Channel> = OnceLock::new();
        CHANNEL.get_or_init(Channel::new)
    }

    /// `ln f(x | bit)` at node `n`.
    pub(crate) fn ln_density(&self, n: usize, x: f64, bit: bool) -> f64 {
        let s = if bit { 1.0 } else { -1.0 };
        let u = (x - s) * self.inv_tau[n];
        let nu = self.nu[n];
        self.ln_norm[n] - 0.5 * (nu + 1.0) * (u * u / nu).ln_1p()
    }
}

/// Soft-value log-likelihoods of one track, per channel node.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SoftEvidence {
    /// `ll[b][j][n]`: sum over the slots at phase `j` of `ln f(x | b)` at node `n` (nodes
    /// innermost: a word's log-likelihood at every node is a sum of contiguous rows).
    pub(crate) ll: [[[f64; NODES]; PHASES]; 2],
    /// The same per phase `index mod 2` (the unconfigured pattern).
    pub(crate) alt: [[[f64; 2]; 2]; NODES],
    /// Sum over all slots of `ln((f(x | 0) + f(x | 1)) / 2)`: random bits.
    pub(crate) noise: [f64; NODES],
}

impl SoftEvidence {
    pub(crate) fn new() -> SoftEvidence {
        SoftEvidence {
            ll: [[[0.0; NODES]; PHASES]; 2],
            alt: [[[0.0; 2]; 2]; NODES],
            noise: [0.0; NODES],
        }
    }

    /// Appends every value little-endian ([`crate::checkpoint`]).
    pub(crate) fn write(&self, out: &mut Vec<u8>) {
        use crate::bytes::put_f64s;
        put_f64s(out, self.ll.as_flattened().as_flattened());
        put_f64s(out, self.alt.as_flattened().as_flattened());
        put_f64s(out, &self.noise);
    }

    /// Reads back what [`SoftEvidence::write`] wrote.
    pub(crate) fn read(
        r: &mut crate::bytes::Reader<'_>,
    ) -> Result<Box<SoftEvidence>, crate::Error> {
        let mut s = Box::new(SoftEvidence::new());
        r.f64s(s.ll.as_flattened_mut().as_flattened_mut())?;
        r.f64s(s.alt.as_flattened_mut().as_flattened_mut())?;
        r.f64s(&mut s.noise)?;
        Ok(s)
    }

    /// Multiplies every log-likelihood by `m` (fading: older slots count for less).
    pub(crate) fn fade(&mut self, m: f64) {
        if m == 1.0 {
            return;
        }
        self.ll.iter_mut().flatten().flatten().for_each(|a| *a *= m);
        for n in 0..NODES {
            self.alt[n].iter_mut().flatten().for_each(|a| *a *= m);
            self.noise[n] *= m;
        }
    }

    /// Adds a slot with soft value `x` at identifier phase `phase` and pattern phase `alt`.
    pub(crate) fn push(&mut self, phase: usize, alt: usize, x: f64) {
        let ch = Channel::get();
        for n in 0..NODES {
            let l0 = ch.ln_density(n, x, false);
            let l1 = ch.ln_density(n, x, true);
            self.ll[0][phase][n] += l0;
            self.ll[1][phase][n] += l1;
            self.alt[n][0][alt] += l0;
            self.alt[n][1][alt] += l1;
            self.noise[n] += super::ln_add(l0, l1) - std::f64::consts::LN_2;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_node_is_a_normalised_density() {
        let ch = Channel::get();
        for n in 0..NODES {
            // Midpoint rule over a wide range, in the variable u = (x - 1) / tau.
            let tau = 1.0 / ch.inv_tau[n];
            let (lo, hi, steps) = (-4000.0, 4000.0, 800_000);
            let h = (hi - lo) / steps as f64;
            let mut sum = 0.0;
            for i in 0..steps {
                let u = lo + h * (i as f64 + 0.5);
                sum += ch.ln_density(n, 1.0 + u * tau, true).exp() * tau * h;
            }
            // The Cauchy's tails beyond ±4000 scales hold 2/(π 4000) of its mass.
            let missing = if ch.nu[n] == 1.0 { 1.6e-4 } else { 1e-6 };
            assert!((sum - 1.0).abs() < missing + 1e-4, "node {n}: {sum}");
        }
        assert!((1.0 / ch.inv_tau[0] - TAU_MIN).abs() < 1e-12);
        assert!((1.0 / ch.inv_tau[SCALES - 1] - TAU_MAX).abs() < 1e-9);
    }

    #[test]
    fn a_value_favours_the_bit_it_is_near() {
        let ch = Channel::get();
        for n in 0..NODES {
            assert!(ch.ln_density(n, 0.9, true) > ch.ln_density(n, 0.9, false));
            assert!(ch.ln_density(n, -0.2, false) > ch.ln_density(n, -0.2, true));
            // Zero says nothing about the bit.
            let d = ch.ln_density(n, 0.0, true) - ch.ln_density(n, 0.0, false);
            assert!(d.abs() < 1e-12);
        }
    }
}
