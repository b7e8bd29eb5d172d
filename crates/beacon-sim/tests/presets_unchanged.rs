//! Every preset renders bit-identically to the simulator before the field nuisances were added:
//! the nuisance options default to off and take code paths of their own.
//!
//! The digests below were recorded with the simulator at commit e77d24a (before any nuisance
//! existed). A change here means the presets' frames or truth changed: that needs a reason and a
//! new recording, never a silent update.

use beacon_sim::{FrameTruth, Lighting, Scenario, Simulator};

/// FNV-1a, 64 bit.
fn fnv(hash: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *hash ^= u64::from(b);
        *hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
}

/// The truth fields that existed before the nuisances, in a fixed text form.
fn truth_text(t: &FrameTruth) -> String {
    let mut s = format!("{} {} {:?} {:?}", t.frame, t.t_ns, t.vehicle, t.camera);
    for b in &t.beacons {
        s += &format!(
            "|{} {} {:?} {:?} {:?} {} {:?} {:?}",
            b.index, b.id, b.position, b.distance_m, b.pixel, b.in_view, b.bit, b.peak_dn
        );
    }
    s
}

fn digest(sc: Scenario, frames: &[usize]) -> (u64, u64) {
    let sim = Simulator::new(sc, 1).unwrap();
    let mut buf = vec![0u8; sim.width() as usize * sim.height() as usize];
    let (mut img, mut truth) = (0xcbf2_9ce4_8422_2325u64, 0xcbf2_9ce4_8422_2325u64);
    for &i in frames {
        let t = sim.render(i, &mut buf);
        fnv(&mut img, &buf);
        fnv(&mut truth, truth_text(&t).as_bytes());
    }
    (img, truth)
}

fn presets() -> Vec<(&'static str, Scenario, Vec<usize>)> {
    vec![
        (
            "standstill 100 m day",
            Scenario::standstill(100.0, 10.0, Lighting::Day),
            vec![0, 7, 500],
        ),
        (
            "standstill 40 m night",
            Scenario::standstill(40.0, 10.0, Lighting::Night),
            vec![0, 333],
        ),
        (
            "drive day",
            Scenario::drive(Lighting::Day),
            vec![0, 1100, 2269],
        ),
        (
            "drive night",
            Scenario::drive(Lighting::Night),
            vec![5, 1500],
        ),
        (
            "street day",
            Scenario::street(Lighting::Day),
            vec![0, 3000, 6899],
        ),
        (
            "street night",
            Scenario::street(Lighting::Night),
            vec![1, 4321],
        ),
    ]
}

#[test]
fn presets_render_as_before() {
    let want: &[(&str, u64, u64)] = &[
        (
            "standstill 100 m day",
            0x9d04_0ea0_3809_6c82,
            0x9fe3_e74f_f5ba_1323,
        ),
        (
            "standstill 40 m night",
            0x53be_55d7_f883_cb56,
            0xa6d0_2fa0_4d38_9b86,
        ),
        ("drive day", 0xa8d1_b1a9_c3b8_e442, 0xf1c7_daee_844d_76d5),
        ("drive night", 0x6fd4_d521_7f16_b595, 0x27e4_986a_20e9_02a5),
        ("street day", 0xed47_77ca_2501_1731, 0x19d0_c365_828b_6905),
        ("street night", 0x1e03_eb8d_90d0_2ffc, 0x9e0f_b221_fb7f_7db7),
    ];
    let mut got = Vec::new();
    for (name, sc, frames) in presets() {
        let (img, truth) = digest(sc, &frames);
        got.push((name, img, truth));
    }
    for (name, img, truth) in &got {
        println!("(\"{name}\", {img:#018x}, {truth:#018x}),");
    }
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g, w, "{}: frames or truth changed", w.0);
    }
}
