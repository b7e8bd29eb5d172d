use beacon_sim::{Lighting, Scenario, Simulator};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let night = a[1] == "night";
    let frame: usize = a[2].parse().unwrap();
    let sc = match a[3].as_str() { "street" => Scenario::street(if night {Lighting::Night} else {Lighting::Day}), _ => Scenario::drive(if night {Lighting::Night} else {Lighting::Day}) };
    let sim = Simulator::new(sc, 1).unwrap();
    let mut buf = vec![0u8; 1600 * 1200];
    let t = sim.render(frame, &mut buf);
    std::fs::write("/tmp/frame.raw", &buf).unwrap();
    for b in &t.beacons { if b.in_view { eprintln!("{} {:?} d={:.1} peak={:.1} bit={:?}", b.id, b.pixel, b.distance_m, b.peak_dn, b.bit); } }
}
