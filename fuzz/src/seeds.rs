//! Seed inputs made by our own writers (the capture writer, the CDR and protocol encoders), in
//! addition to the committed corpus (`corpus/`, partly copied from `../shared/fixtures`).

use beacon_capture::messages::{Header, Imu, NavSatFix, Odometry, StringMsg};
use beacon_capture::ros;
use beacon_capture::{CaptureWriter, Compression, WriterOptions};
use beacon_core::Id;
use beacon_proto::{Request, Response};

/// A small bright blob on a dark 16x12 frame, moved by `shift` columns: what a beacon looks like.
fn blob(shift: usize) -> Vec<u8> {
    let (w, h) = (16, 12);
    let mut px = vec![3u8; w * h];
    for y in 4..7 {
        for x in (5 + shift)..(8 + shift) {
            px[y * w + x] = 200;
        }
    }
    px
}

/// MCAP files written by [`CaptureWriter`]: three frames, each compression, with ground truth
/// and an odometry message.
pub fn mcap() -> Vec<Vec<u8>> {
    let dir = tempfile::tempdir().expect("seed folder");
    let mut out = Vec::new();
    for (i, compression) in [Compression::None, Compression::Lz4, Compression::Zstd]
        .into_iter()
        .enumerate()
    {
        let path = dir.path().join(format!("seed{i}.mcap"));
        let opts = WriterOptions {
            compression,
            ..WriterOptions::default()
        };
        let mut w = CaptureWriter::create(&path, &opts).expect("seed writer");
        for k in 0..3u64 {
            let t = 1_700_000_000_000_000_000 + k * 10_000_000;
            w.write_frame(t, 16, 12, 16, &blob(k as usize))
                .expect("seed frame");
            w.write_ground_truth(t, "{\"t_ns\":0,\"beacons\":[]}")
                .expect("seed truth");
            let odom = Odometry {
                header: Header::new(t, "odom"),
                child_frame_id: "base_link".into(),
                ..Odometry::default()
            };
            w.write("/odom", t, &odom).expect("seed odometry");
        }
        w.finish().expect("seed finish");
        out.push(std::fs::read(&path).expect("read seed"));
    }
    out
}

/// CDR messages: an image, and one of each sensor message type.
pub fn cdr() -> Vec<Vec<u8>> {
    let mut image = Vec::new();
    beacon_capture::encode_image(
        &mut image,
        1_700_000_000_000_000_000,
        "camera",
        12,
        16,
        "mono8",
        16,
        &blob(0),
    )
    .expect("seed image");
    let mut out = vec![image];
    let mut push = |r: Result<(), ros::CdrError>, v: &mut Vec<u8>| {
        r.expect("seed message");
        out.push(std::mem::take(v));
    };
    let mut v = Vec::new();
    push(
        ros::encode_message(
            &StringMsg {
                data: "{\"x\":1}".into(),
            },
            &mut v,
        ),
        &mut v,
    );
    push(ros::encode_message(&Odometry::default(), &mut v), &mut v);
    push(ros::encode_message(&Imu::default(), &mut v), &mut v);
    push(ros::encode_message(&NavSatFix::default(), &mut v), &mut v);
    out
}

/// Frame folders ([`crate::targets::folder`] inputs): two PGM frames, and a PGM and a PNG.
pub fn folder() -> Vec<Vec<u8>> {
    let pgm = |px: &[u8]| {
        let mut f = b"P5\n16 12\n255\n".to_vec();
        f.extend_from_slice(px);
        f
    };
    let mut two_pgm = vec![0b0000_0000];
    two_pgm.extend(pgm(&blob(0)));
    two_pgm.extend_from_slice(crate::targets::FILE_SEPARATOR);
    two_pgm.extend(pgm(&blob(1)));
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&blob(2), 16, 12, image::ExtendedColorType::L8)
        .expect("seed png");
    let mut mixed = vec![0b0000_0100];
    mixed.extend(pgm(&blob(0)));
    mixed.extend_from_slice(crate::targets::FILE_SEPARATOR);
    mixed.extend(png);
    vec![two_pgm, mixed]
}

use image::ImageEncoder;

/// Decoder inputs ([`crate::targets::decoder`]): a blob over 40 frames 10 ms apart, in both
/// modes, and one with a time jump and a repeated time.
pub fn decoder() -> Vec<Vec<u8>> {
    let frames = |flags: u8, times: &[u8]| {
        let mut v = vec![flags];
        for (k, &tb) in times.iter().enumerate() {
            // 16x12, no padding.
            v.extend_from_slice(&[15, 11, 0, tb]);
            v.extend(blob(k % 6));
        }
        v
    };
    let steady = [10u8; 40];
    let mut jumpy = [10u8; 20];
    jumpy[5] = 0;
    jumpy[9] = 199;
    jumpy[12] = 205;
    vec![
        frames(0b011, &steady),
        frames(0b010, &steady),
        frames(0b101, &jumpy),
    ]
}

/// Protocol streams ([`crate::targets::proto`]): every request kind and two responses, encoded
/// and delimited, alone and in one stream.
pub fn proto() -> Vec<Vec<u8>> {
    let reqs = [
        Request::GetInfo,
        Request::SetId(Id::parse("101100111000").expect("seed id")),
        Request::SetBitPeriod { us: 70_000 },
        Request::SetBrightness { percent: 80 },
        Request::Identify,
        Request::Test { mask: 0x00FF },
        Request::Save,
        Request::Reset,
        Request::Run,
        Request::Off,
    ];
    let resps = [
        Response::Done,
        Response::Error(beacon_proto::Error::BadCrc {
            found: 1,
            computed: 2,
        }),
    ];
    let mut stream = Vec::new();
    let mut out = Vec::new();
    let mut wire = [0u8; beacon_proto::MAX_WIRE];
    for (i, r) in reqs.iter().enumerate() {
        let n = r.encode(i as u8 + 1, &mut wire).expect("seed request");
        stream.extend_from_slice(&wire[..n]);
        out.push(wire[..n].to_vec());
    }
    for (i, r) in resps.iter().enumerate() {
        let n = r.encode(i as u8 + 1, &mut wire).expect("seed response");
        stream.extend_from_slice(&wire[..n]);
        out.push(wire[..n].to_vec());
    }
    out.push(stream);
    out
}

/// The writer-made seeds of target `name`.
pub fn for_target(name: &str) -> Vec<Vec<u8>> {
    match name {
        "mcap" => mcap(),
        "cdr" => cdr(),
        "folder" => folder(),
        "decoder" => decoder(),
        "proto" => proto(),
        "mcap_records" | "cdr_images" | "frame_folders" | "proto_sessions" | "flash_store"
        | "cli_options" => unstructured(name),
        _ => Vec::new(),
    }
}

/// Seeds of a structure-aware target: any bytes decode to some spec, so a few random strings
/// of different lengths are a start; libFuzzer's corpus grows from coverage from there.
fn unstructured(name: &str) -> Vec<Vec<u8>> {
    let tag = name
        .bytes()
        .fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(u64::from(b)));
    let mut rng = beacon_sim::rng::SplitMix::new(tag, 7);
    [64usize, 256, 1024, 4096]
        .iter()
        .map(|&n| (0..n).map(|_| rng.next_u64() as u8).collect())
        .collect()
}
