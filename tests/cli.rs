//! The command-line contract: output fields, exact symmetry, refinement, and clear refusals.

use std::process::Command;

fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_chemoswim")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn json(args: &[&str]) -> serde_json::Value {
    let (ok, out, err) = run(args);
    assert!(ok, "{args:?} failed: {err}");
    serde_json::from_str(&out).unwrap()
}

fn refused(args: &[&str], needle: &str) {
    let (ok, _, err) = run(args);
    assert!(!ok, "{args:?} should fail");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    assert!(err.contains(needle), "{args:?}: message {err:?} should mention {needle:?}");
}

const MIDDLE: [&str; 8] =
    ["kinematics", "--swimmer", "chain", "--hinges", "9", "--theta", "0,0,0,0,0,0,0,0,0", "--rates"];

#[test]
fn kinematics_mirror_symmetry_is_exact() {
    let mut args = MIDDLE.to_vec();
    args.extend(["0,0,0,0,1,0,0,0,0", "--format", "json"]);
    let v = json(&args);
    let w = v["rotation_rate"].as_f64().unwrap();
    assert!((w + 0.5).abs() < 1e-13, "{w}");
    let u = v["rear_tip_velocity"].as_array().unwrap();
    assert!(u[0].as_f64().unwrap().abs() < 1e-14 && u[1].as_f64().unwrap().abs() > 1e-3);
    assert!(v["force_residual"].as_f64().unwrap() < 1e-10);
    assert!(v["torque_residual"].as_f64().unwrap() < 1e-10);
    let p = &v["pressure"];
    assert_eq!(p["points"].as_array().unwrap().len(), 11);
    assert!(p["front_tip"].as_f64().is_some() && p["rear_tip"].as_f64().is_some());
    assert!(v["centroid_velocity"].as_array().unwrap().len() == 2);
}

#[test]
fn kinematics_converges_under_refinement() {
    let theta = "0.3,-0.2,0.5,0.1,-0.4,0.2,0.3,-0.1,0.2";
    let rates = "0.5,-1,0.3,0.8,-0.2,0.1,-0.6,0.4,0.9";
    let w = |f: &str, q: &str, weights: &str| {
        let v = json(&[
            "kinematics",
            "--swimmer",
            "chain",
            "--hinges",
            "9",
            "--theta",
            theta,
            "--rates",
            rates,
            "--force-per-link",
            f,
            "--quadrature-per-link",
            q,
            "--quadrature-weights",
            weights,
            "--format",
            "json",
        ]);
        v["rotation_rate"].as_f64().unwrap()
    };
    // The trapezoid rule converges monotonically here (errors against the finest level,
    // measured: 1.6e-3, 2.5e-4 at 4/8 and 16/64).
    let (a, b, c) = (w("4", "8", "trapezoid"), w("16", "64", "trapezoid"), w("32", "128", "trapezoid"));
    assert!((b - c).abs() < (a - c).abs(), "{a} {b} {c}");
    assert!((b - c).abs() < 0.02 * c.abs(), "{b} vs {c}");
    // Uniform weights (the default) over-weigh the tips by half a spacing, a first-order error
    // that is small here but not monotone (measured: 1.5e-4, 2.0e-5, 8.7e-5 at 4/8, 8/16,
    // 16/32 against 64/128): both rules reach the same limit.
    let (u_coarse, u_fine, u_finest) = (w("4", "8", "uniform"), w("32", "128", "uniform"), w("64", "128", "uniform"));
    assert!((u_coarse - u_finest).abs() < 1e-3 * u_finest.abs(), "{u_coarse} vs {u_finest}");
    assert!((u_fine - u_finest).abs() < 1e-5 * u_finest.abs(), "{u_fine} vs {u_finest}");
    let t_finest = w("64", "128", "trapezoid");
    assert!((u_finest - t_finest).abs() < 1e-4 * t_finest.abs(), "uniform {u_finest}, trapezoid {t_finest}");
}

#[test]
fn ring_kinematics_and_closure_refusal() {
    let v = json(&["kinematics", "--swimmer", "ring", "--hinges", "6", "--format", "json"]);
    assert_eq!(v["pressure"]["points"].as_array().unwrap().len(), 6);
    let open = "1.0,1.0,1.0,1.0,1.0,1.0";
    refused(&["kinematics", "--swimmer", "ring", "--hinges", "6", "--theta", open], "do not close");
}

#[test]
fn bad_input_is_refused_with_a_clear_message() {
    refused(&["kinematics", "--swimmer", "chain", "--hinges", "2"], "at least 3 hinges");
    refused(&["kinematics", "--swimmer", "chain", "--hinges", "3", "--theta", "0,0"], "expected 3 values, got 2");
    refused(&["kinematics", "--swimmer", "chain", "--hinges", "3", "--theta", "0,2.0,0"], "theta[1] = 2");
    refused(
        &["kinematics", "--swimmer", "chain", "--hinges", "3", "--theta", "0,NaN,0"],
        "theta[1] is not a finite number",
    );
    refused(&["kinematics", "--swimmer", "chain", "--hinges", "3", "--rates", "0,inf,0"], "rates[1] is not a finite");
    refused(&["kinematics", "--swimmer", "chain", "--hinges", "3", "--bogus", "1"], "--bogus");
    refused(&["kinematics", "--swimmer", "chain", "--hinges", "3", "--epsilon", "-1"], "epsilon");
    // A chain of 5 hinges folded into a closed square crosses itself once bounds allow it.
    refused(
        &["kinematics", "--swimmer", "chain", "--hinges", "5", "--theta", "1.6,1.6,1.6,1.6,0", "--bound", "symmetric"],
        "outside its bound",
    );
    refused(&["bench", "--batch", "0"], "batch");
    refused(&["simulate", "--backend", "gpu"], "CPU only");
    refused(&["bench", "--backend", "quantum"], "quantum");
}

#[test]
fn crossing_links_are_refused() {
    let dir = std::env::temp_dir().join(format!("chemoswim-cross-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("cross.toml");
    // theta_hat = 3.0 allows a shape that folds the chain over itself.
    std::fs::write(
        &cfg,
        "duration = 1.0\n[swimmer]\ntopology = \"chain\"\nhinges = 5\nbound = { kind = \"symmetric\", theta_hat = 3.0 }\n[gait]\nkind = \"square\"\namplitude = 2.5\nperiod = 20.0\n",
    )
    .unwrap();
    refused(&["simulate", "--config", cfg.to_str().unwrap(), "--output", dir.to_str().unwrap()], "links");
}

#[test]
fn simulate_default_writes_trajectory_and_summary() {
    let dir = std::env::temp_dir().join(format!("chemoswim-sim-{}", std::process::id()));
    let v = json(&["simulate", "--output", dir.to_str().unwrap(), "--format", "json"]);
    let speed = v["mean_speed"].as_f64().unwrap();
    assert!(speed > 0.005 && speed < 0.05, "travelling-wave speed {speed}");
    assert_eq!(v["periods"].as_u64(), Some(10));
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    assert!(csv.starts_with("t,x,y,heading,theta_1,"));
    assert!(csv.lines().count() > 100);
    assert!(dir.join("summary.json").exists());
}

#[test]
fn config_errors_name_the_key() {
    let dir = std::env::temp_dir().join(format!("chemoswim-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let unknown = dir.join("unknown.toml");
    std::fs::write(&unknown, "duration = 1.0\nspeed = 3\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n[gait]\nkind = \"square\"\namplitude = 0.3\nperiod = 8.0\n").unwrap();
    refused(&["simulate", "--config", unknown.to_str().unwrap()], "speed");
    let fast = dir.join("fast.toml");
    std::fs::write(&fast, "duration = 1.0\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n[gait]\nkind = \"square\"\namplitude = 0.5\nperiod = 1.0\n").unwrap();
    refused(&["simulate", "--config", fast.to_str().unwrap()], "exceeds omega_hat");
    let nan = dir.join("nan.toml");
    std::fs::write(&nan, "duration = nan\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n[gait]\nkind = \"square\"\namplitude = 0.5\nperiod = 8.0\n").unwrap();
    refused(&["simulate", "--config", nan.to_str().unwrap()], "duration");
}

#[test]
fn shipped_configs_run() {
    for cfg in ["configs/simulate-ring-wave.toml", "configs/simulate-chain-purcell.toml"] {
        let dir = std::env::temp_dir().join(format!("chemoswim-shipped-{}-{}", std::process::id(), cfg.len()));
        let path = format!("{}/{cfg}", env!("CARGO_MANIFEST_DIR"));
        let v = json(&["simulate", "--config", &path, "--output", dir.to_str().unwrap(), "--format", "json"]);
        let moves = v["mean_speed"].as_f64().unwrap() > 1e-4 || v["mean_rotation_rate"].as_f64().unwrap().abs() > 1e-3;
        assert!(moves, "{cfg}: {v}");
    }
}

#[test]
fn bench_prints_its_rates() {
    let v =
        json(&["bench", "--swimmer", "ring", "--hinges", "6", "--steps", "2", "--repeats", "2", "--format", "json"]);
    assert!(v["rl_steps_per_second"].as_f64().unwrap() > 0.0);
    assert!(v["solves_per_second"].as_f64().unwrap() > 0.0);
}

#[test]
fn csv_rates_drive_the_swimmer_and_bad_rows_are_named() {
    let dir = std::env::temp_dir().join(format!("chemoswim-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Square stroke of a 3-hinge chain written as a rate table: the same motion as `square`.
    let table = dir.join("rates.csv");
    std::fs::write(&table, "t,r1,r2,r3\n0,0.5,0,0\n2,0,0,0.5\n4,-0.5,0,0\n6,0,0,-0.5\n").unwrap();
    let cfg = dir.join("csv.toml");
    std::fs::write(
        &cfg,
        format!(
            "duration = 8.0\n[swimmer]\ntopology = \"chain\"\nhinges = 3\n[gait]\nkind = \"csv\"\npath = \"{}\"\n",
            table.display()
        ),
    )
    .unwrap();
    let v = json(&["simulate", "--config", cfg.to_str().unwrap(), "--output", dir.to_str().unwrap()]);
    assert!(v["mean_speed"].as_f64().unwrap() > 1e-4, "{v}");
    std::fs::write(&table, "t,r1,r2,r3\n0,0.5,0,0\n1,0.1,zz,0\n").unwrap();
    refused(&["simulate", "--config", cfg.to_str().unwrap()], "rates.csv:3");
}

#[test]
fn eval_and_sweep_refuse_bad_requests_before_running() {
    let root = env!("CARGO_MANIFEST_DIR");
    let vortex = format!("{root}/configs/scenarios/vortex-chain.toml");
    refused(&["eval", "--scenario", &vortex, "--deterministic"], "--deterministic needs --policy");
    refused(&["sweep", "--scenario", &vortex, "--param", "flow.sped", "--values", "0.1"], "no `sped`");
    refused(&["sweep", "--scenario", &vortex, "--param", "flow.cell", "--values", "1,-1"], "flow.cell");
    refused(&["sweep", "--scenario", &vortex, "--param", "flow.speed"], "--values");
    refused(&["eval", "--scenario", "/no/such.toml"], "/no/such.toml");
}

/// `--trace` writes the run row by row (the star's 8 angles, its actions, rewards) and the
/// shape over two strokes; the star's pictures draw it arm by arm.
#[test]
fn eval_skill_traces_the_run_of_a_star() {
    let dir = std::env::temp_dir().join(format!("chemoswim-trace-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stem = dir.join("star");
    let policy = concat!(env!("CARGO_MANIFEST_DIR"), "/policies/star-forward");
    let v = json(&[
        "eval-skill",
        "--policy",
        policy,
        "--warmup",
        "5",
        "--steps",
        "40",
        "--trace",
        stem.to_str().unwrap(),
        "--picture",
        dir.join("stroke").to_str().unwrap(),
    ]);
    assert!(v["path_speed"].as_f64().unwrap() > 0.0);
    let csv = std::fs::read_to_string(dir.join("star.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 1 + 46, "a header, the start and 45 steps");
    let columns = rows[0].split(',').count();
    assert_eq!(columns, 5 + 8 + 8 + 2, "{}", rows[0]);
    assert!(rows.iter().all(|r| r.split(',').count() == columns));
    assert!(dir.join("star.png").exists() && dir.join("star.svg").exists() && dir.join("stroke.png").exists());
}

#[test]
fn eval_skill_side_by_side_draws_and_animates_the_pair() {
    let dir = std::env::temp_dir().join(format!("chemoswim-pair-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (gif, stem) = (dir.join("pair.gif"), dir.join("pair"));
    let policy = concat!(env!("CARGO_MANIFEST_DIR"), "/policies/chain-forward");
    let v = json(&[
        "eval-skill",
        "--policy",
        policy,
        "--side-by-side",
        "1.0",
        "--warmup",
        "0",
        "--steps",
        "24",
        "--gif",
        gif.to_str().unwrap(),
        "--picture",
        stem.to_str().unwrap(),
    ]);
    assert_eq!(v["distance"].as_f64(), Some(1.0));
    assert!(v.get("vertices").is_none(), "the frames stay out of the JSON");
    let bytes = std::fs::read(&gif).unwrap();
    assert!(bytes.starts_with(b"GIF89a") && bytes.len() > 10_000, "{} bytes", bytes.len());
    assert!(dir.join("pair.png").exists() && dir.join("pair.svg").exists());
}

#[test]
fn every_command_names_the_bad_file_and_its_key() {
    let dir = std::env::temp_dir().join(format!("chemoswim-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let both = |args: &[&str], file: &str, key: &str| {
        let (ok, _, err) = run(args);
        assert!(!ok && !err.contains("panicked"), "{args:?}: {err}");
        assert!(err.contains(file) && err.contains(key), "{args:?}: {err:?} should name {file} and {key}");
    };
    let train = write(
        "train.toml",
        "name = \"t\"\niterations = 0\n[scenario]\nname = \"s\"\n[scenario.swimmer]\ntopology = \"chain\"\nhinges = 5\n",
    );
    both(&["train", "--config", &train, "--runs", dir.to_str().unwrap()], &train, "iterations");
    let scenario = write(
        "scenario.toml",
        "name = \"s\"\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n[env]\nsensors = [\"angles\", \"concentration\"]\n\
         [[env.field.sources]]\nstrength = 1.0\npath = { kind = \"static\", x = 4.0, y = 0.0 }\n[success]\nradius = -1.0\n",
    );
    both(&["eval", "--scenario", &scenario, "--samples", "1"], &scenario, "radius");
    let sweep = ["sweep", "--scenario", &scenario, "--param", "env.field.sources.0.strength", "--values", "-1"];
    both(&sweep, &scenario, "radius");
    let simulate = write("simulate.toml", "duration = -1.0\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n");
    both(&["simulate", "--config", &simulate], &simulate, "duration");
    let policy = dir.join("policy");
    std::fs::create_dir_all(&policy).unwrap();
    std::fs::write(policy.join("policy.json"), "{ \"format\": 1 }").unwrap();
    let meta = policy.join("policy.json");
    both(&["eval-skill", "--policy", policy.to_str().unwrap()], meta.to_str().unwrap(), "policy");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn backend_auto_takes_a_hardware_adapter_only() {
    use chemoswim::gpu::{AdapterChoice, GpuContext, Opened};
    let any = GpuContext::open(AdapterChoice::Any).expect("adapter survey");
    let hardware = matches!(&any, Opened::Device(ctx) if !ctx.is_software());
    drop(any);
    let args = ["bench", "--backend", "auto", "--hinges", "3", "--steps", "1", "--repeats", "1", "--format", "json"];
    let (ok, out, err) = run(&args);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let backend = v["backend"].as_str().unwrap();
    if hardware {
        assert_eq!(backend, "gpu", "{err}");
        assert!(err.contains("auto took gpu"), "{err}");
    } else {
        // A software rasterizer (lavapipe under CI) is no GPU for `auto`, and it says why.
        assert_eq!(backend, "cpu", "{err}");
        assert!(
            err.contains("auto uses cpu:") && (err.contains("only software adapters") || err.contains("no adapter")),
            "{err}"
        );
    }
    // `--backend gpu` still takes whatever adapter there is, and says when it is software.
    if let Opened::Device(ctx) = GpuContext::open(AdapterChoice::Any).unwrap() {
        let mut gpu = args.to_vec();
        gpu[2] = "gpu";
        let (ok, _, err) = run(&gpu);
        assert!(ok, "{err}");
        assert_eq!(err.contains("a software rasterizer"), ctx.is_software(), "{err}");
    }
}

#[test]
fn adapters_lists_what_each_backend_takes() {
    let v = json(&["adapters", "--format", "json"]);
    let rows = v.as_array().unwrap();
    if rows.is_empty() {
        assert!(std::env::var("CI").map_or(true, |v| v != "true"), "CI=true but no adapter is listed");
        return;
    }
    assert_eq!(rows.iter().filter(|r| r["taken_by_gpu"] == true).count(), 1, "{v}");
    assert!(rows.iter().filter(|r| r["taken_by_auto"] == true).count() <= 1, "{v}");
    for r in rows {
        // `auto` never takes a software rasterizer.
        assert!(!(r["taken_by_auto"] == true && r["device_type"] == "Cpu"), "{r}");
        let b = &r["largest_batch"];
        let stored = b["chain_stored"].as_u64().unwrap();
        // Matrix-free holds 4n instead of n^2 values per swimmer: more swimmers fit.
        assert!(stored > 0 && b["chain_matrix_free"].as_u64().unwrap() > stored, "{r}");
        let binding = r["limits"]["max_storage_buffer_binding_size"].as_u64().unwrap();
        // The paper's chain stores an 85 x 85 f32 system per swimmer.
        assert!(
            stored * 85 * 85 * 4 <= binding
                && (stored + 1) * 85 * 85 * 4 > binding.min(r["limits"]["max_buffer_size"].as_u64().unwrap()),
            "{r}"
        );
    }
}

/// Without `--primitives`, `eval` takes the shipped primitives of the scenario's body: an
/// extensible ring swims `policies/extensible-ring-forward` (the rigid ring's skill senses no
/// strains); a rigid ring keeps `policies/ring-forward`. Read off the plan of a dry run.
#[test]
fn eval_takes_the_primitives_of_the_scenarios_body() {
    let root = env!("CARGO_MANIFEST_DIR");
    let dir = std::env::temp_dir().join(format!("chemoswim-body-prims-{}", std::process::id()));
    for (scenario, want, not) in [
        ("static-source-extensible-ring", "policies/extensible-ring-forward", "policies/ring-forward"),
        ("static-source-ring", "policies/ring-forward", "extensible-ring-forward"),
    ] {
        let out = dir.join(scenario);
        let (ok, _, err) = run(&[
            "eval",
            "--scenario",
            &format!("{root}/configs/scenarios/{scenario}.toml"),
            "--policy",
            &format!("{root}/policies/ring-chemotaxis"),
            "--samples",
            "2",
            "--slurm",
            "--dry-run",
            "--output",
            out.to_str().unwrap(),
        ]);
        assert!(ok, "{scenario}: {err}");
        let plan = std::fs::read_to_string(out.join("plan.json")).unwrap();
        assert!(plan.contains(want) && !plan.contains(not), "{scenario}: {plan}");
    }
    let _ = std::fs::remove_dir_all(dir);
}
