//! `irbeacon codebook`: generation, constraints checked independently, `--check`, bad input.

use crate::util::{irbeacon, stderr, stdout};

/// Cyclic Hamming distance computed here from strings, independently of beacon-core.
fn cyclic_distance(a: &str, b: &str) -> usize {
    let n = b.len();
    (0..n)
        .map(|k| {
            let rot: String = b[k..].chars().chain(b[..k].chars()).collect();
            a.chars().zip(rot.chars()).filter(|(x, y)| x != y).count()
        })
        .min()
        .unwrap()
}

fn json_ids(args: &[&str]) -> Vec<String> {
    let o = irbeacon(args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_str(&stdout(&o)).expect("JSON array")
}

#[test]
fn json_lists_335_classes() {
    let ids = json_ids(&["codebook", "--json"]);
    assert_eq!(ids.len(), 335);
    for (i, a) in ids.iter().enumerate() {
        assert_eq!(a.len(), 12);
        for b in &ids[i + 1..] {
            assert!(cyclic_distance(a, b) >= 1, "{a} and {b} are rotations");
        }
    }
}

#[test]
fn min_distance_three_holds_pairwise() {
    let ids = json_ids(&["codebook", "--min-distance", "3", "--json"]);
    assert!(ids.len() >= 2, "{ids:?}");
    for (i, a) in ids.iter().enumerate() {
        // each member is also at distance >= 3 from its own non-trivial rotations
        let self_d = (1..12)
            .map(|k| {
                let rot: String = a[k..].chars().chain(a[..k].chars()).collect();
                a.chars().zip(rot.chars()).filter(|(x, y)| x != y).count()
            })
            .min()
            .unwrap();
        assert!(self_d >= 3, "{a} self-distance {self_d}");
        for b in &ids[i + 1..] {
            assert!(cyclic_distance(a, b) >= 3, "{a} {b}");
        }
    }
}

#[test]
fn check_reports_distance_one_between_paper_ids() {
    let o = irbeacon(&[
        "codebook",
        "--check",
        "000100110010,010100100110,000101010100",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert_eq!(out.matches("valid").count(), 3, "{out}");
    assert!(out.contains("d(000100110010, 010100100110) = 1"), "{out}");
}

#[test]
fn check_flags_invalid_ids() {
    let o = irbeacon(&["codebook", "--check", "000100110010,010101010101,0001"]);
    assert_eq!(o.status.code(), Some(1));
    let out = stdout(&o);
    assert!(out.contains("periodic"), "{out}");
    assert!(out.contains("expected 12"), "{out}");
}

#[test]
fn bad_arguments_exit_2() {
    let o = irbeacon(&["codebook", "--bits", "40"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--bits"), "{}", stderr(&o));
}
