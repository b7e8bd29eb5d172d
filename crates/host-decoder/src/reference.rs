//! The reference patch that the paper's shape test compares proposals with.
//!
//! By default it is symbol `1` rendered from the contract's geometry (4 x 4 groups at 1.5 cm
//! pitch) at a nominal distance through a pixel-integrated Gaussian point-spread function and
//! scaled to a peak value, the same rendering as the OpenCV reference decoder; a real crop can
//! be loaded from an 8-bit grayscale image instead.

use std::path::Path;

use beacon_core::{group_offset, Symbol, GROUP_PITCH_M};

use crate::moments::Moments;
use crate::Error;

/// How the default reference is rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceParams {
    /// Distance in metres (default 25).
    pub distance_m: f64,
    /// Focal length in pixels (default 2000).
    pub focal_px: f64,
    /// Standard deviation of the Gaussian PSF in pixels (default 0.8).
    pub psf_sigma_px: f64,
    /// Peak value after scaling (default 255).
    pub peak: f64,
}

impl Default for ReferenceParams {
    fn default() -> Self {
        ReferenceParams {
            distance_m: 25.0,
            focal_px: 2000.0,
            psf_sigma_px: 0.8,
            peak: 255.0,
        }
    }
}

/// A grayscale reference patch and its Hu invariants.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Side lengths.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Pixels, row-major, no padding.
    pub pixels: Vec<u8>,
    /// Hu invariants of the patch.
    pub hu: [f64; 7],
}

impl Reference {
    /// A reference from pixels (row-major, `width * height` bytes).
    pub fn from_pixels(width: usize, height: usize, pixels: Vec<u8>) -> Reference {
        let hu = Moments::of_patch(&pixels, width, height, width).hu();
        Reference {
            width,
            height,
            pixels,
            hu,
        }
    }

    /// Symbol `1` rendered with `p` (see the module documentation).
    pub fn render(p: &ReferenceParams) -> Reference {
        let pitch = GROUP_PITCH_M * p.focal_px / p.distance_m;
        let sigma = p.psf_sigma_px.max(1e-3);
        let size = (2.0 * (2.25 * pitch + 3.0 * sigma).ceil() + 1.0).clamp(3.0, 255.0) as usize;
        let half = (size as f64 - 1.0) / 2.0;
        let mut img = vec![0.0f64; size * size];
        let s2 = sigma * std::f64::consts::SQRT_2;
        let pattern = Symbol::One.pattern();
        let mut cx = vec![0.0; size];
        let mut cy = vec![0.0; size];
        for (r, row) in pattern.iter().enumerate() {
            for (c, &on) in row.iter().enumerate() {
                if !on {
                    continue;
                }
                let [ox, oy] = group_offset(r, c);
                let (gx, gy) = (ox * pitch, oy * pitch);
                // Pixel-integrated Gaussian: differences of erf at the pixel edges.
                let edge = |i: usize, g: f64| 0.5 * libm::erf((i as f64 - 0.5 - half - g) / s2);
                for i in 0..size {
                    cx[i] = edge(i + 1, gx) - edge(i, gx);
                    cy[i] = edge(i + 1, gy) - edge(i, gy);
                }
                for y in 0..size {
                    for x in 0..size {
                        img[y * size + x] += cy[y] * cx[x];
                    }
                }
            }
        }
        let max = img.iter().cloned().fold(0.0, f64::max);
        let scale = if max > 0.0 { p.peak / max } else { 0.0 };
        let pixels = img
            .iter()
            .map(|v| (v * scale).round_ties_even().clamp(0.0, 255.0) as u8)
            .collect();
        Reference::from_pixels(size, size, pixels)
    }

    /// Loads a real crop from an 8-bit grayscale PNG/PGM.
    pub fn load(path: &Path) -> Result<Reference, Error> {
        let img = image::open(path).map_err(|e| Error::Reference {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let color = img.color();
        let gray = match img {
            image::DynamicImage::ImageLuma8(g) => g,
            _ => {
                return Err(Error::Reference {
                    path: path.to_path_buf(),
                    reason: format!("image is {color:?}, expected 8-bit grayscale (L8)"),
                })
            }
        };
        let (w, h) = gray.dimensions();
        if w < 2 || h < 2 || gray.as_raw().iter().all(|&v| v == 0) {
            return Err(Error::Reference {
                path: path.to_path_buf(),
                reason: format!("{w}x{h} crop is too small or black"),
            });
        }
        Ok(Reference::from_pixels(
            w as usize,
            h as usize,
            gray.into_raw(),
        ))
    }
}

impl Default for Reference {
    fn default() -> Self {
        Reference::render(&ReferenceParams::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_reference_is_a_13px_diagonal() {
        let r = Reference::default();
        assert_eq!((r.width, r.height), (13, 13));
        assert_eq!(r.pixels.iter().copied().max(), Some(255));
        let m = Moments::of_patch(&r.pixels, 13, 13, 13);
        assert!(m.orientation() > 0.5);
        // Symmetric about the centre.
        let (cx, cy) = m.centroid().unwrap();
        assert!((cx - 6.0).abs() < 1e-9 && (cy - 6.0).abs() < 1e-9);
    }

    #[test]
    fn loading_rejects_colour_and_missing_files() {
        let dir = std::env::temp_dir().join(format!("irbeacon-ref-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("rgb.png");
        image::RgbImage::new(4, 4).save(&p).unwrap();
        let e = Reference::load(&p).unwrap_err().to_string();
        assert!(e.contains("expected 8-bit grayscale"), "{e}");
        assert!(Reference::load(&dir.join("none.png")).is_err());
        let g = dir.join("g.png");
        let r = Reference::default();
        image::GrayImage::from_raw(13, 13, r.pixels.clone())
            .unwrap()
            .save(&g)
            .unwrap();
        assert_eq!(Reference::load(&g).unwrap(), r);
        std::fs::remove_dir_all(&dir).ok();
    }
}
