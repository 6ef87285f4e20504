//! The Python module (`pip install ./python`) under its pytest suite: this test writes what the
//! Rust library computes for a few steps and a policy's actions (the reference the Python side
//! must equal bit for bit), then runs `python3 -m pytest python/tests`. Without the module
//! installed it prints a skip line; under CI=true that is a failure (.ci/run installs it).

use chemoswim::env::Scenario;
use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Steps of the static-source chain scenario (3 swimmers, seed 5) and a policy's actions, as
/// the Rust library gives them.
fn reference() -> serde_json::Value {
    let text = std::fs::read_to_string(root().join("configs/scenarios/static-source-chain.toml")).unwrap();
    let mut sc = Scenario::from_toml(&text).unwrap();
    sc.batch = 3;
    sc.seed = 5;
    let mut env = sc.build_cpu(1).unwrap();
    let mut steps = Vec::new();
    for k in 0..4 {
        let actions: Vec<f64> = (0..27).map(|i| 0.8 * ((i * 7 + k * 3) % 11) as f64 / 10.0 - 0.4).collect();
        let out = env.step(&actions).unwrap();
        steps.push(serde_json::json!({
            "actions": actions,
            "observations": out.observations,
            "rewards": out.rewards,
            "centroid": out.info.iter().map(|i| i.centroid).collect::<Vec<_>>(),
        }));
    }
    let policy = chemoswim::hierarchy::train::Policy::load(&root().join("policies/chain-forward")).unwrap();
    let obs: Vec<f32> = (0..3 * policy.meta.observation_len).map(|k| ((k % 13) as f32 - 6.0) / 10.0).collect();
    let acts = policy.act(&obs, 3);
    serde_json::json!({ "scenario": "configs/scenarios/static-source-chain.toml", "num_envs": 3, "seed": 5,
        "steps": steps, "policy": "policies/chain-forward", "policy_observations": obs, "policy_actions": acts })
}

#[test]
fn the_python_module_passes_its_tests() {
    let importable = Command::new("python3").args(["-c", "import chemoswim, pytest"]).output();
    if !importable.as_ref().is_ok_and(|o| o.status.success()) {
        let why = importable.map_or_else(|e| e.to_string(), |o| String::from_utf8_lossy(&o.stderr).into_owned());
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("CI=true but the Python module is not installed (pip install ./python pytest): {why}");
        }
        eprintln!("skip: the Python module is not installed (pip install ./python pytest)");
        return;
    }
    let file = std::env::temp_dir().join(format!("chemoswim-python-reference-{}.json", std::process::id()));
    std::fs::write(&file, serde_json::to_vec(&reference()).unwrap()).unwrap();
    let out = Command::new("python3")
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "python/tests"])
        .current_dir(root())
        .env("CHEMOSWIM_REFERENCE", &file)
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    eprintln!("{text}");
    let _ = std::fs::remove_file(&file);
    assert!(out.status.success(), "pytest failed:\n{text}");
}
