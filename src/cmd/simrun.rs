//! Streams simulated frames straight into decoders: rendering on all cores, decoding in order.

use beacon_capture::Frame;
use beacon_sim::{FrameTruth, Simulator};
use host_decoder::eval::TruthFrame;
use rayon::prelude::*;

/// Frames rendered per batch; one batch renders while the previous one is decoded.
const BATCH: usize = 16;

/// The subset of the simulator's ground truth that evaluation needs (the same fields the
/// simulator writes on `/irbeacon/ground_truth`).
pub fn truth_frame(t: &FrameTruth) -> TruthFrame {
    host_decoder::eval::truth_from_json(&serde_json::to_value(t).unwrap_or_default()).unwrap_or(
        TruthFrame {
            t_ns: t.t_ns,
            vehicle: Default::default(),
            beacons: Vec::new(),
        },
    )
}

type Batch = Vec<(Vec<u8>, FrameTruth)>;

fn render_batch(sim: &Simulator, start: usize, batch: &mut Batch) {
    let n = sim.frame_count();
    let size = sim.width() as usize * sim.height() as usize;
    let count = BATCH.min(n.saturating_sub(start));
    batch.resize_with(count, || (vec![0u8; size], FrameTruth::default()));
    batch.truncate(count);
    batch
        .par_iter_mut()
        .enumerate()
        .for_each(|(j, (buf, truth))| {
            *truth = sim.render(start + j, buf);
        });
}

/// Renders every frame of `sim` (in parallel, one batch ahead) and calls `f` with each frame
/// and its truth in order. `f` returns `false` to stop early.
pub fn stream(sim: &Simulator, mut f: impl FnMut(&Frame<'_>, &FrameTruth) -> bool) {
    let n = sim.frame_count();
    let (w, h) = (sim.width(), sim.height());
    let mut cur: Batch = Vec::with_capacity(BATCH);
    let mut next: Batch = Vec::with_capacity(BATCH);
    render_batch(sim, 0, &mut cur);
    let mut start = 0;
    while !cur.is_empty() {
        let next_start = start + cur.len();
        let mut go_on = true;
        std::thread::scope(|s| {
            let more = next_start < n;
            if !more {
                next.clear();
            }
            let next_ref = &mut next;
            let worker = more.then(|| s.spawn(move || render_batch(sim, next_start, next_ref)));
            for (i, (buf, truth)) in cur.iter().enumerate() {
                if !go_on {
                    break;
                }
                let Ok(frame) = Frame::new_checked(start + i, truth.t_ns, w, h, w, buf) else {
                    continue;
                };
                go_on = f(&frame, truth);
            }
            if let Some(wk) = worker {
                let _ = wk.join();
            }
        });
        if !go_on {
            break;
        }
        std::mem::swap(&mut cur, &mut next);
        start = next_start;
    }
}

/// Maps `f` over `items` on as many plain threads as there are cores, keeping the order.
/// Plain threads, not rayon's: each job renders with rayon itself, and a rayon worker blocked
/// on a job that waits for the pool would deadlock it.
pub fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let workers = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .min(items.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
    let slots = std::sync::Mutex::new(&mut out);
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(item) = items.get(i) else { break };
                let r = f(item);
                if let Ok(mut o) = slots.lock() {
                    o[i] = Some(r);
                }
            });
        }
    });
    out.into_iter().map(|r| r.expect("every job ran")).collect()
}
