//! Numerical faults injected into a running batch: a NaN or an infinity in one swimmer's
//! actions or state is caught at that step and named by the swimmer's index; the others go on.
//! The actions are checked in the environment, before any backend, so this holds for the GPU
//! backend too.

use chemoswim::env::Scenario;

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
