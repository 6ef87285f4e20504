//! Numerical faults injected into a running batch: a NaN or an infinity in one swimmer's
//! actions, state, flow or field is caught at that step and named by the swimmer's index; the
//! others go on, on either backend. A GPU lost mid-run is a clear error, and the state the
//! environment holds resumes on the CPU.

mod common;
use chemoswim::env::{EnvBackend, Scenario, VecEnv};
use std::sync::Arc;

fn scenario() -> Scenario {
    Scenario::from_toml(
        r#"
name = "faults"
batch = 4
seed = 2
jitter = { position = 3.0, heading = 3.0 }
[swimmer]
topology = "chain"
hinges = 9
[env]
sensors = ["angles", "concentration"]
[[env.field.sources]]
strength = 1.0
path = { kind = "static", x = 4.0, y = 0.0 }
"#,
    )
    .unwrap()
}

#[test]
fn a_nan_or_infinite_action_fails_that_swimmer_only() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut env = scenario().build_cpu(2).unwrap();
        let mut a: Vec<f64> = (0..36).map(|i| 0.5 * (0.3 * i as f64).sin()).collect();
        a[2 * 9 + 4] = bad;
        let out = env.step(&a);
        eprintln!("{bad}: {:?}", out.as_ref().map(|o| &o.failures));
        let out = out.unwrap();
        assert_eq!(out.failures.iter().map(|f| f.index).collect::<Vec<_>>(), vec![2], "{bad}: {:?}", out.failures);
        // The others go on, now and after.
        for _ in 0..3 {
            let o = env.step(&vec![0.4; 36]).unwrap();
            assert!(o.failures.is_empty());
            assert!(o.observations.iter().all(|x| x.is_finite()));
        }
        assert_eq!(env.frozen(), &[false, false, true, false]);
    }
}

#[test]
fn a_nan_in_a_restored_state_is_refused_by_swimmer() {
    let mut env = scenario().build_cpu(2).unwrap();
    env.step(&vec![0.3; 36]).unwrap();
    for (field, at) in [("theta", 3 * 9 + 1), ("pose", 3 * 3 + 2)] {
        let mut snap = env.snapshot();
        match field {
            "theta" => snap.state.theta[at] = f64::NAN,
            _ => snap.state.pose[at] = f64::INFINITY,
        }
        let e = env.restore(&snap).unwrap_err().to_string();
        eprintln!("{field}: {e}");
        assert!(e.contains('3') && e.contains(field), "{field}: {e}");
    }
    // The environment is untouched by the refused restores.
    assert!(env.step(&vec![0.3; 36]).unwrap().failures.is_empty());
}

/// The backends to test: the CPU, and the GPU where there is one (a skip line otherwise; a
/// failure under CI=true).
fn backends() -> Vec<(&'static str, EnvBackend)> {
    let mut out = vec![("cpu", EnvBackend::Cpu { threads: 2 })];
    if let Some(ctx) = common::gpu() {
        out.push(("gpu", EnvBackend::Gpu(ctx, Default::default())));
    }
    out
}

fn actions(step: usize) -> Vec<f64> {
    (0..36).map(|i| 0.6 * (0.3 * i as f64 + 0.7 * step as f64).sin()).collect()
}

/// Steps `env` with [`actions`] from step `from` to `to`; the centroids of every step.
fn run(env: &mut VecEnv, from: usize, to: usize) -> Vec<Vec<[f64; 2]>> {
    (from..to)
        .map(|k| {
            let out = env.step(&actions(k)).unwrap();
            assert!(out.observations.iter().all(|x| x.is_finite()), "step {k}");
            assert!(out.rewards.iter().all(|x| x.is_finite()), "step {k}");
            out.info.iter().map(|i| i.centroid).collect()
        })
        .collect()
}

#[test]
fn a_nan_arising_in_a_swimmers_state_fails_it_alone_on_either_backend() {
    for (name, backend) in backends() {
        let mut clean = scenario().build(&backend).unwrap();
        let mut faulty = scenario().build(&backend).unwrap();
        assert_eq!(run(&mut clean, 0, 3), run(&mut faulty, 0, 3));
        // Past every check, inside the backend's own memory (the GPU's buffers on the GPU).
        faulty.inject_state_fault(1).unwrap();
        let (a, b) = (clean.step(&actions(3)).unwrap(), faulty.step(&actions(3)).unwrap());
        eprintln!("{name}: {:?}", b.failures);
        assert!(a.failures.is_empty());
        assert_eq!(b.failures.iter().map(|f| f.index).collect::<Vec<_>>(), vec![1], "{name}: {:?}", b.failures);
        assert_eq!(faulty.frozen(), &[false, true, false, false], "{name}");
        assert!(b.observations.iter().all(|x| x.is_finite()) && b.rewards.iter().all(|x| x.is_finite()), "{name}");
        // The others go on as if nothing had happened, bit for bit.
        let (ca, cb) = (run(&mut clean, 4, 8), run(&mut faulty, 4, 8));
        for (sa, sb) in ca.iter().zip(&cb) {
            for i in [0, 2, 3] {
                assert_eq!(sa[i], sb[i], "{name}: swimmer {i}");
            }
            assert!(sb[1].iter().all(|x| x.is_finite()), "{name}: the failed swimmer rests where it was");
        }
    }
}

/// A field that is not a number wherever it is sensed (a user's field gone wrong).
struct BrokenField;

impl chemoswim::sim::field::ChemicalField for BrokenField {
    fn concentration(&self, _x: [f64; 2], t: f64) -> f64 {
        if t > 0.3 { f64::NAN } else { 1.0 }
    }
    fn gradient(&self, _x: [f64; 2], _t: f64) -> [f64; 2] {
        [0.0, 0.0]
    }
}

#[test]
fn a_field_that_gives_a_nan_fails_the_swimmer_that_senses_it() {
    for (name, backend) in backends() {
        let mut env = scenario().build(&backend).unwrap();
        env.set_field(2, Arc::new(BrokenField)).unwrap();
        let first = env.step(&actions(0)).unwrap();
        assert!(first.failures.is_empty(), "{name}: fine until t = 0.3 (one step of 0.2)");
        let out = env.step(&actions(1)).unwrap();
        eprintln!("{name}: {:?}", out.failures);
        assert_eq!(out.failures.iter().map(|f| f.index).collect::<Vec<_>>(), vec![2], "{name}");
        assert!(out.failures[0].reason.contains("observation"), "{name}: {:?}", out.failures);
        assert!(out.observations.iter().all(|x| x.is_finite()), "{name}: the failed swimmer observes zeros");
        assert_eq!(env.frozen(), &[false, false, true, false]);
        run(&mut env, 2, 5);
    }
}

#[test]
fn a_nan_flow_in_a_restored_state_is_refused_by_swimmer() {
    let mut env = scenario().build_cpu(2).unwrap();
    env.step(&vec![0.3; 36]).unwrap();
    let mut snap = env.snapshot();
    snap.state.flow[2] = Some(chemoswim::sim::stokes::flow::FlowConfig::Uniform { ux: f64::NAN, uy: 0.0 });
    let e = env.restore(&snap).unwrap_err().to_string();
    assert!(e.contains("swimmer 2") && e.contains("flow"), "{e}");
    let mut snap = env.snapshot();
    snap.pressure[3 * 11 + 1] = f64::INFINITY; // 11 vertices per swimmer
    let e = env.restore(&snap).unwrap_err().to_string();
    assert!(e.contains("swimmer 3") && e.contains("pressure"), "{e}");
    assert!(env.step(&vec![0.3; 36]).unwrap().failures.is_empty());
}

#[test]
fn a_lost_gpu_is_a_clear_error_and_its_state_goes_on_on_the_cpu() {
    let Some(ctx) = common::gpu() else { return };
    let mut on_gpu = scenario().build(&EnvBackend::Gpu(ctx.clone(), Default::default())).unwrap();
    run(&mut on_gpu, 0, 2);
    let saved = on_gpu.snapshot();
    ctx.device.destroy();
    let Err(e) = on_gpu.step(&actions(2)) else { panic!("a step on a lost device fails") };
    let e = e.to_string();
    eprintln!("{e}");
    assert!(e.contains("was lost") && e.contains("--backend cpu"), "{e}");
    assert!(ctx.lost().is_some());
    // What the environment held before the loss goes on on the CPU.
    let mut on_cpu = scenario().build_cpu(2).unwrap();
    on_cpu.restore(&saved).unwrap();
    run(&mut on_cpu, 2, 4);
}

#[test]
fn a_training_run_whose_gpu_is_lost_stops_with_a_message_and_resumes_on_the_cpu() {
    if common::gpu().is_none() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("chemoswim-lost-gpu-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("small.toml");
    std::fs::write(
        &cfg,
        "name = \"small\"\niterations = 12\nseed = 11\nthreads = 1\ncheckpoint_every = 2\n[scenario]\n\
         name = \"small-chain\"\nbatch = 2\n[scenario.swimmer]\ntopology = \"chain\"\nhinges = 5\n[ppo]\n\
         rollout_steps = 4\nminibatch = 4\nepochs = 1\n[net]\nhidden = [8]\n",
    )
    .unwrap();
    let bin = env!("CARGO_BIN_EXE_chemoswim");
    // The fault hook destroys the device at the 30th step, in the 8th iteration (4 steps each).
    let out = std::process::Command::new(bin)
        .args(["train", "--backend", "gpu", "--config"])
        .arg(&cfg)
        .arg("--runs")
        .arg(&dir)
        .env(chemoswim::gpu::LOSE_DEVICE_AFTER, "30")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}");
    assert_eq!(out.status.code(), Some(1), "an error exit: {err}");
    assert!(err.contains("was lost") && err.contains("--backend cpu") && !err.contains("panicked"), "{err}");
    let run = dir.join("small");
    let kept = chemoswim::hierarchy::train::read_metrics(&run).unwrap().len();
    assert!((6..8).contains(&kept), "the iterations before the loss are kept: {kept}");
    let out =
        std::process::Command::new(bin).args(["train", "--backend", "cpu", "--resume"]).arg(&run).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let its: Vec<usize> =
        chemoswim::hierarchy::train::read_metrics(&run).unwrap().iter().map(|m| m.iteration).collect();
    assert_eq!(its, (1..=12).collect::<Vec<_>>(), "every iteration once, the last ones on the CPU");
    std::fs::remove_dir_all(&dir).unwrap();
}
