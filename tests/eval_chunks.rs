//! Evaluations split into chunks of samples: a chunked evaluation equals one run of all its
//! samples bit for bit (starts, coarse draws and sampled adjustments are seeded per sample),
//! finished chunks are kept in the output folder, and an interrupted evaluation resumes from
//! them; a folder written by another evaluation is refused.

use chemoswim::Topology;
use chemoswim::env::Scenario;
use chemoswim::hierarchy::primitives::{Primitives, default_primitives, load_primitives};
use chemoswim::hierarchy::train::Policy;
use chemoswim::tools::evaluate::{Chunking, Controller, EvalOptions, EvalReport, Trajectories, run, run_chunked};
use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The static-source chain scenario with a short time limit (a few high-level steps).
fn scenario() -> Scenario {
    let text = std::fs::read_to_string(root().join("configs/scenarios/static-source-chain.toml")).unwrap();
    let mut s = Scenario::from_toml(&text).unwrap();
    s.success.time_limit = 12.0;
    s.jitter.position = 0.5;
    s
}

fn primitives(t: Topology) -> chemoswim::Result<Primitives> {
    load_primitives(t, &default_primitives(t))
}

fn learned(sampled: bool) -> Controller {
    let dir = root().join("policies/chain-chemotaxis");
    Controller::Learned { policy: Box::new(Policy::load(&dir).unwrap()), dir, sampled }
}

fn opts(samples: usize) -> EvalOptions {
    EvalOptions { samples, seed: 5, threads: 2, gpu: None, progress: false, squeeze_reach: None }
}

/// The report as JSON without its wall-clock time, for exact comparison.
fn timeless(r: &EvalReport) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap();
    v.as_object_mut().unwrap().remove("wall_seconds");
    v
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("chemoswim-chunks-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn chunked(controller: &Controller, chunk: usize, resume: bool, dir: Option<&Path>) -> (EvalReport, Trajectories) {
    let chunking = Chunking { chunk, resume, inputs: vec!["test".into()], ..Default::default() };
    run_chunked(&scenario(), &primitives, &opts(5), controller, &chunking, dir).unwrap()
}

#[test]
fn chunks_of_samples_equal_one_run_bit_for_bit() {
    for controller in [Controller::Baseline { reselect_every: 1 }, learned(false), learned(true)] {
        let (whole, whole_traj) =
            run(&scenario(), primitives(Topology::Chain).unwrap(), &opts(5), &controller).unwrap();
        assert_eq!(whole.outcomes.len(), 5);
        assert!(whole_traj.iter().all(|t| t.len() > 3), "{}", whole.controller);
        for chunk in [1, 2, 3] {
            let (parts, parts_traj) = chunked(&controller, chunk, false, None);
            assert_eq!(timeless(&parts), timeless(&whole), "{} in chunks of {chunk}", whole.controller);
            assert_eq!(parts_traj, whole_traj, "{} in chunks of {chunk}", whole.controller);
        }
    }
    // The samples differ from each other (so the comparison above could fail).
    let (r, _) = chunked(&Controller::Baseline { reselect_every: 1 }, 5, false, None);
    assert!(r.outcomes.windows(2).all(|w| w[0].final_distance != w[1].final_distance), "{r:?}");
}

#[test]
fn an_interrupted_evaluation_resumes_from_its_chunks() {
    let dir = scratch("resume");
    let base = Controller::Baseline { reselect_every: 20 };
    let (whole, whole_traj) = chunked(&base, 2, false, Some(&dir));
    let chunks = dir.join("chunks");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&chunks).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let names: Vec<String> = files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["samples-000000-000001.json", "samples-000002-000003.json", "samples-000004-000004.json"]);
    assert!(dir.join("plan.json").exists());
    // As if killed during the second chunk, with the third's file corrupted and the first kept.
    std::fs::remove_file(&files[1]).unwrap();
    let bytes = std::fs::read(&files[2]).unwrap();
    std::fs::write(&files[2], &bytes[..bytes.len() / 2]).unwrap();
    let first_written = std::fs::metadata(&files[0]).unwrap().modified().unwrap();
    let (resumed, resumed_traj) = chunked(&base, 2, true, Some(&dir));
    assert_eq!(timeless(&resumed), timeless(&whole));
    assert_eq!(resumed_traj, whole_traj);
    assert_eq!(std::fs::metadata(&files[0]).unwrap().modified().unwrap(), first_written, "kept, not run again");
    let chunk_of = |b: &[u8]| {
        let mut v: serde_json::Value = serde_json::from_slice(b).unwrap();
        v.as_object_mut().unwrap().remove("wall_seconds");
        v
    };
    assert_eq!(chunk_of(&std::fs::read(&files[2]).unwrap()), chunk_of(&bytes), "the cut chunk was run again");
    // A resume of another evaluation into this folder is refused, naming what differs.
    let other = Chunking { chunk: 2, resume: true, inputs: vec!["test".into()], ..Default::default() };
    let err = run_chunked(&scenario(), &primitives, &EvalOptions { seed: 6, ..opts(5) }, &base, &other, Some(&dir))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("plan.json") && err.contains("seed was 5, now 6"), "{err}");
    let other = Chunking { chunk: 3, ..other };
    let err = run_chunked(&scenario(), &primitives, &opts(5), &base, &other, Some(&dir)).err().unwrap().to_string();
    assert!(err.contains("chunk was 2, now 3"), "{err}");
    let mut s = scenario();
    s.success.time_limit = 13.0;
    let other = Chunking { chunk: 2, ..other };
    let err = run_chunked(&s, &primitives, &opts(5), &base, &other, Some(&dir)).err().unwrap().to_string();
    assert!(err.contains("the scenario differs"), "{err}");
    // Without --resume the folder's chunks are dropped and the evaluation runs anew.
    let (fresh, _) = chunked(&base, 5, false, Some(&dir));
    assert_eq!(timeless(&fresh), timeless(&whole));
    assert_eq!(std::fs::read_dir(&chunks).unwrap().count(), 1);
    // A plan that cannot be read is refused by name, not overwritten.
    std::fs::write(dir.join("plan.json"), b"{ not json").unwrap();
    let other = Chunking { chunk: 5, resume: true, inputs: vec!["test".into()], ..Default::default() };
    let err = run_chunked(&scenario(), &primitives, &opts(5), &base, &other, Some(&dir)).err().unwrap().to_string();
    assert!(err.contains("plan.json") && err.contains("cannot be read"), "{err}");
    // Swimmers in one fluid move together: they are not split.
    let mut s = scenario();
    s.shared_fluid = Some(Default::default());
    let err = run_chunked(&s, &primitives, &opts(5), &base, &Chunking { chunk: 2, ..Default::default() }, None)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("chunk"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}
