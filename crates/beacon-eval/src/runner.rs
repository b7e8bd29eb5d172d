//! The experiment runner: simulated frames streamed straight into decoders (rendering on all
//! cores, decoding in order), independent experiments in parallel, and every report scored
//! against the simulator's ground truth.

use beacon_capture::Frame;
use beacon_core::Id;
use beacon_sim::{FrameTruth, Scenario, Simulator};
use host_decoder::pipeline::DecoderConfig;
use host_decoder::session::{DecodeSession, SessionOptions};
use host_decoder::Report;
use rayon::prelude::*;

use crate::error::Result;
use crate::metrics::{evaluate, CaptureEval};
use crate::truth::{TruthFrame, ASSOC_RADIUS_PX};

/// Frames rendered per batch; one batch renders while the previous one is decoded.
const BATCH: usize = 16;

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
    out.into_iter()
        .map(|r| r.expect("every job ran: each worker fills the slots it takes"))
        .collect()
}

/// The reports of one simulation decoded by several configurations, and its ground truth.
#[derive(Debug, Clone)]
pub struct Decoded {
    /// One report per configuration, in configuration order.
    pub reports: Vec<Report>,
    /// The ground truth of every frame.
    pub truth: Vec<TruthFrame>,
}

/// Simulates `scenario` once (seed `seed`) and decodes every frame with each configuration.
pub fn decode_simulation(
    scenario: Scenario,
    seed: u64,
    configs: &[DecoderConfig],
    ids: &[Id],
) -> Result<Decoded> {
    let sim = Simulator::new(scenario, seed)?;
    let mut sessions: Vec<DecodeSession> = configs
        .iter()
        .map(|c| DecodeSession::new("simulation", c.clone(), ids, SessionOptions::default()))
        .collect::<Result<_, _>>()?;
    let mut truth = Vec::with_capacity(sim.frame_count());
    let mut failed = None;
    stream(&sim, |frame, t| {
        for s in &mut sessions {
            if let Err(e) = s.feed(Ok(*frame), &mut ()) {
                failed = Some(e);
                return false;
            }
        }
        truth.push(TruthFrame::from_sim(t));
        true
    });
    if let Some(e) = failed {
        return Err(e.into());
    }
    Ok(Decoded {
        reports: sessions.iter().map(DecodeSession::report).collect(),
        truth,
    })
}

/// Simulates each job once (its scenario and seed, from `scenario`), in parallel, decodes it
/// with every configuration and scores each report: one `Vec` of evaluations per job, in
/// configuration order. `done` is called after each job (for a progress bar).
pub fn evaluate_jobs<J: Sync>(
    jobs: &[J],
    configs: &[DecoderConfig],
    ids: &[Id],
    scenario: impl Fn(&J) -> Result<(Scenario, u64)> + Sync,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<Vec<CaptureEval>>> {
    parallel_map(jobs, |job| {
        let (sc, seed) = scenario(job)?;
        let run = decode_simulation(sc, seed, configs, ids)?;
        done();
        Ok(run
            .reports
            .iter()
            .map(|r| evaluate(r, &run.truth, ASSOC_RADIUS_PX))
            .collect())
    })
    .into_iter()
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_sim::Lighting;

    #[test]
    fn parallel_map_keeps_the_order() {
        let items: Vec<u64> = (0..37).collect();
        assert_eq!(
            parallel_map(&items, |&x| x * x),
            items.iter().map(|x| x * x).collect::<Vec<_>>()
        );
        assert!(parallel_map(&[] as &[u8], |&x| x).is_empty());
    }

    #[test]
    fn stream_gives_every_frame_in_order_and_stops_when_asked() {
        let sim = Simulator::new(Scenario::standstill(60.0, 0.4, Lighting::Night), 3).unwrap();
        let mut seen = Vec::new();
        stream(&sim, |f, t| {
            assert_eq!(f.t_ns, t.t_ns);
            seen.push(f.index);
            true
        });
        assert_eq!(seen, (0..sim.frame_count()).collect::<Vec<_>>());
        let mut n = 0;
        stream(&sim, |_, _| {
            n += 1;
            n < 20
        });
        assert_eq!(n, 20);
    }

    #[test]
    fn a_short_standstill_is_decoded_and_scored_in_every_configuration() {
        let ids = crate::paper::ids();
        let configs = [DecoderConfig::paper(), DecoderConfig::robust()];
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let evals = evaluate_jobs(
            &[60.0],
            &configs,
            &ids,
            |&d| Ok((Scenario::standstill(d, 3.0, Lighting::Night), 1)),
            &|| {
                calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            },
        )
        .unwrap();
        assert_eq!(calls.into_inner(), 1);
        assert_eq!(evals.len(), 1);
        for e in &evals[0] {
            assert_eq!(e.frames, 300);
            let b = &e.beacons[0];
            assert_eq!(b.id, "000100110010");
            assert!(b.bits >= 20 && b.error_bits == 0, "{b:?}");
            assert!(b.first.is_some() && e.wrong_identifications == 0, "{e:?}");
        }
    }
}
