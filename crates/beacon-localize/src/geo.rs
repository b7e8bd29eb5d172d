//! WGS84 geodetic coordinates, Earth-centred Earth-fixed (ECEF) coordinates and a local
//! East-North-Up (ENU) tangent frame.
//!
//! The conversion is the exact ellipsoidal one (geodetic -> ECEF -> rotation into the tangent
//! plane at the origin), not a flat-Earth approximation, so a map may span several kilometres
//! without distorting distances.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// WGS84 semi-major axis in metres.
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS84 first eccentricity squared, `f (2 - f)`.
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A WGS84 position: latitude and longitude in degrees, ellipsoidal height in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Geodetic {
    /// Latitude in degrees, north positive.
    pub lat_deg: f64,
    /// Longitude in degrees, east positive.
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid in metres.
    pub height_m: f64,
}

impl Geodetic {
    /// ECEF coordinates of this position, metres.
    pub fn to_ecef(&self) -> Vector3<f64> {
        let (sl, cl) = self.lat_deg.to_radians().sin_cos();
        let (so, co) = self.lon_deg.to_radians().sin_cos();
        let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
        let h = self.height_m;
        Vector3::new(
            (n + h) * cl * co,
            (n + h) * cl * so,
            (n * (1.0 - WGS84_E2) + h) * sl,
        )
    }

    /// The geodetic position of an ECEF point (iterative; converges to well below a
    /// millimetre in a handful of steps for any point more than a few kilometres from the
    /// Earth's centre).
    pub fn from_ecef(p: &Vector3<f64>) -> Geodetic {
        let lon = p.y.atan2(p.x);
        let r = (p.x * p.x + p.y * p.y).sqrt();
        let mut lat = p.z.atan2(r * (1.0 - WGS84_E2));
        let mut h = 0.0;
        for _ in 0..12 {
            let (sl, cl) = lat.sin_cos();
            let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
            // Near the poles cos(lat) vanishes, so take the height from the z component there.
            h = if cl.abs() > sl.abs() {
                r / cl - n
            } else {
                p.z / sl - n * (1.0 - WGS84_E2)
            };
            let next = p.z.atan2(r * (1.0 - WGS84_E2 * n / (n + h)));
            let done = (next - lat).abs() < 1e-14;
            lat = next;
            if done {
                break;
            }
        }
        Geodetic {
            lat_deg: lat.to_degrees(),
            lon_deg: lon.to_degrees(),
            height_m: h,
        }
    }
}

/// A local East-North-Up frame tangent to the WGS84 ellipsoid at an origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnuFrame {
    origin: Geodetic,
    origin_ecef: Vector3<f64>,
    /// Rows are the east, north and up unit vectors in ECEF.
    ecef_to_enu: Matrix3<f64>,
}

impl EnuFrame {
    /// The ENU frame whose origin is `origin`.
    pub fn new(origin: Geodetic) -> EnuFrame {
        let (sl, cl) = origin.lat_deg.to_radians().sin_cos();
        let (so, co) = origin.lon_deg.to_radians().sin_cos();
        #[rustfmt::skip]
        let ecef_to_enu = Matrix3::new(
            -so,       co,      0.0,
            -sl * co, -sl * so, cl,
             cl * co,  cl * so, sl,
        );
        EnuFrame {
            origin,
            origin_ecef: origin.to_ecef(),
            ecef_to_enu,
        }
    }

    /// The origin of the frame.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// East, north and up of a geodetic position, metres.
    pub fn to_enu(&self, g: &Geodetic) -> Vector3<f64> {
        self.ecef_to_enu * (g.to_ecef() - self.origin_ecef)
    }

    /// The geodetic position of a local ENU point.
    pub fn to_geodetic(&self, enu: &Vector3<f64>) -> Geodetic {
        Geodetic::from_ecef(&(self.origin_ecef + self.ecef_to_enu.transpose() * enu))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values computed with pymap3d 3.x (an independent implementation):
    // geodetic2ecef / geodetic2enu / enu2geodetic.

    #[test]
    fn ecef_matches_reference() {
        let p = Geodetic {
            lat_deg: 48.137,
            lon_deg: 11.575,
            height_m: 520.0,
        }
        .to_ecef();
        assert!((p.x - 4_177_999.822_107_390_5).abs() < 1e-6, "{p}");
        assert!((p.y - 855_720.557_193_091_5).abs() < 1e-6, "{p}");
        assert!((p.z - 4_727_443.090_591_923).abs() < 1e-6, "{p}");
        // On the equator at the prime meridian the point lies on the x axis at radius a.
        let q = Geodetic {
            lat_deg: 0.0,
            lon_deg: 0.0,
            height_m: 0.0,
        }
        .to_ecef();
        assert!((q - Vector3::new(WGS84_A, 0.0, 0.0)).norm() < 1e-9);
        // At the pole it lies on the z axis at the semi-minor axis b = a (1 - f).
        let n = Geodetic {
            lat_deg: 90.0,
            lon_deg: 0.0,
            height_m: 0.0,
        }
        .to_ecef();
        assert!((n.z - WGS84_A * (1.0 - WGS84_F)).abs() < 1e-6);
    }

    #[test]
    fn enu_matches_reference() {
        // The Matterhorn example of MATLAB's geodetic2enu documentation.
        let f = EnuFrame::new(Geodetic {
            lat_deg: 46.017,
            lon_deg: 7.750,
            height_m: 1673.0,
        });
        let e = f.to_enu(&Geodetic {
            lat_deg: 45.976,
            lon_deg: 7.658,
            height_m: 4531.0,
        });
        assert!((e.x - -7_134.757_195_979_873).abs() < 1e-6, "{e}");
        assert!((e.y - -4_556.321_513_845_217).abs() < 1e-6, "{e}");
        assert!((e.z - 2_852.390_423_944_343_6).abs() < 1e-6, "{e}");

        let f = EnuFrame::new(Geodetic {
            lat_deg: -33.87,
            lon_deg: 151.208,
            height_m: 5.0,
        });
        let e = f.to_enu(&Geodetic {
            lat_deg: -33.8688,
            lon_deg: 151.2093,
            height_m: 10.0,
        });
        assert!((e.x - 120.284_738_860_768_13).abs() < 1e-6, "{e}");
        assert!((e.y - 133.103_484_053_628_56).abs() < 1e-6, "{e}");
        assert!((e.z - 4.997_473_112_148_718).abs() < 1e-6, "{e}");
    }

    #[test]
    fn enu_round_trips_to_geodetic() {
        let f = EnuFrame::new(Geodetic {
            lat_deg: 48.137,
            lon_deg: 11.575,
            height_m: 520.0,
        });
        let g = f.to_geodetic(&Vector3::new(1234.5, -678.9, 12.0));
        assert!((g.lat_deg - 48.130_893_709_324_62).abs() < 1e-10, "{g:?}");
        assert!((g.lon_deg - 11.591_583_250_295_919).abs() < 1e-10, "{g:?}");
        assert!((g.height_m - 532.155_407_718_742_6).abs() < 1e-6, "{g:?}");
        for &(lat, lon, h) in &[
            (89.9999, 10.0, 100.0),
            (-89.99, -170.0, -50.0),
            (0.0, 180.0, 0.0),
        ] {
            let g = Geodetic {
                lat_deg: lat,
                lon_deg: lon,
                height_m: h,
            };
            let back = Geodetic::from_ecef(&g.to_ecef());
            assert!((back.lat_deg - lat).abs() < 1e-9, "{back:?}");
            assert!((back.height_m - h).abs() < 1e-5, "{back:?}");
        }
    }

    #[test]
    fn flat_approximation_would_be_wrong_over_kilometres() {
        // 5 km east the tangent plane lies about 2 m above the ellipsoid (d^2 / 2R): a point on
        // the ellipsoid must come out about 2 m *below* the origin's tangent plane.
        let f = EnuFrame::new(Geodetic {
            lat_deg: 0.0,
            lon_deg: 0.0,
            height_m: 0.0,
        });
        let dlon = (5000.0 / WGS84_A).to_degrees();
        let e = f.to_enu(&Geodetic {
            lat_deg: 0.0,
            lon_deg: dlon,
            height_m: 0.0,
        });
        let expected_drop = 5000.0f64.powi(2) / (2.0 * WGS84_A);
        assert!((e.z + expected_drop).abs() < 0.01, "{e}");
    }
}
