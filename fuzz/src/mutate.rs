//! Structure-blind input mutations for the stable harness: bit flips, interesting bytes and
//! size fields, block deletion, duplication and insertion, splices with another corpus input.
//!
//! Randomness is the workspace's one generator (`beacon_sim::rng::SplitMix`), so a run is
//! reproducible from its seed.

use beacon_sim::rng::SplitMix;

/// Values that sit on the edges parsers check: zero, one, sign bits, all ones, powers of two.
const INTERESTING_U32: [u32; 12] = [
    0,
    1,
    2,
    3,
    4,
    0x7F,
    0x80,
    0xFF,
    0x7FFF_FFFF,
    0x8000_0000,
    0xFFFF_FFFE,
    0xFFFF_FFFF,
];

/// Applies one to four random mutations to `data`, splicing from `other` where one is drawn,
/// and keeps the result at most `max_len` bytes.
pub fn mutate(data: &mut Vec<u8>, other: &[u8], max_len: usize, rng: &mut SplitMix) {
    let rounds = 1 + rng.below(4);
    for _ in 0..rounds {
        mutate_once(data, other, rng);
    }
    data.truncate(max_len);
}

fn pos(rng: &mut SplitMix, len: usize) -> usize {
    if len == 0 {
        0
    } else {
        rng.below(len as u64) as usize
    }
}

fn mutate_once(data: &mut Vec<u8>, other: &[u8], rng: &mut SplitMix) {
    let len = data.len();
    match rng.below(11) {
        // Flip one bit.
        0 if len > 0 => {
            let i = pos(rng, len);
            data[i] ^= 1 << rng.below(8);
        }
        // A random byte.
        1 if len > 0 => {
            let i = pos(rng, len);
            data[i] = rng.next_u64() as u8;
        }
        // An interesting byte.
        2 if len > 0 => {
            let i = pos(rng, len);
            data[i] = [0u8, 1, 0x7F, 0x80, 0xFF][rng.below(5) as usize];
        }
        // A size field: an interesting or nearby u32/u64, little-endian (CDR lengths, MCAP record
        // and chunk lengths).
        3 | 4 if len >= 4 => {
            // Half at any offset: MCAP record lengths follow a 1-byte opcode.
            let i = if rng.below(2) == 0 {
                pos(rng, len / 4) * 4
            } else {
                pos(rng, len - 3)
            };
            let old = u32::from_le_bytes(data[i..i + 4].try_into().expect("4 bytes"));
            let v = match rng.below(3) {
                0 => INTERESTING_U32[rng.below(INTERESTING_U32.len() as u64) as usize],
                1 => old.wrapping_add(rng.below(33) as u32).wrapping_sub(16),
                _ => (len as u32)
                    .wrapping_sub(i as u32)
                    .wrapping_add(rng.below(9) as u32)
                    .wrapping_sub(4),
            };
            if rng.below(4) == 0 && i + 8 <= len {
                let wide = if v >= 0x8000_0000 {
                    u64::MAX - u64::from(!v)
                } else {
                    u64::from(v)
                };
                data[i..i + 8].copy_from_slice(&wide.to_le_bytes());
            } else {
                data[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        // Delete a block.
        5 if len > 0 => {
            let i = pos(rng, len);
            let n = 1 + pos(rng, (len - i).min(256));
            data.drain(i..i + n);
        }
        // Duplicate a block in place.
        6 if len > 0 => {
            let i = pos(rng, len);
            let n = 1 + pos(rng, (len - i).min(256));
            let block: Vec<u8> = data[i..i + n].to_vec();
            let at = pos(rng, len + 1);
            data.splice(at..at, block);
        }
        // Insert random bytes.
        7 => {
            let at = pos(rng, len + 1);
            let n = 1 + rng.below(16) as usize;
            let bytes: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            data.splice(at..at, bytes);
        }
        // Truncate.
        8 if len > 0 => {
            let n = pos(rng, len);
            data.truncate(n);
        }
        // Splice: our head, the other input's tail.
        9 if !other.is_empty() => {
            let cut = pos(rng, len + 1);
            let from = pos(rng, other.len());
            data.truncate(cut);
            data.extend_from_slice(&other[from..]);
        }
        // Overwrite a block with one from the other input.
        _ if !other.is_empty() && len > 0 => {
            let from = pos(rng, other.len());
            let n = 1 + pos(rng, (other.len() - from).min(64));
            let at = pos(rng, len);
            let n = n.min(len - at);
            data[at..at + n].copy_from_slice(&other[from..from + n]);
        }
        _ => data.push(rng.next_u64() as u8),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_stay_within_the_length_and_change_the_input() {
        let mut rng = SplitMix::new(7, 0);
        let seed: Vec<u8> = (0..100u8).collect();
        let mut changed = 0;
        for _ in 0..1000 {
            let mut d = seed.clone();
            mutate(&mut d, b"other input", 120, &mut rng);
            assert!(d.len() <= 120);
            changed += usize::from(d != seed);
        }
        assert!(changed > 950, "{changed} of 1000 changed");
    }

    #[test]
    fn empty_inputs_grow() {
        let mut rng = SplitMix::new(1, 0);
        let mut d = Vec::new();
        for _ in 0..50 {
            mutate(&mut d, &[], 64, &mut rng);
        }
        assert!(!d.is_empty());
    }
}
