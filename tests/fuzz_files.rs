//! Corrupted policy files: a shipped policy's `model.bpk` truncated, emptied, extended or with
//! bytes flipped, and its `policy.json` mutated (numbers made extreme, types changed, fields
//! removed, another format), one seed per case: loading and acting never panic, a refusal names
//! the file, a changed `model.bpk` never loads (its CRC-32 is in `policy.json`), and a policy
//! that loads acts with finite actions.

mod common;
use rand::{RngExt, SeedableRng, rngs::StdRng};
use serde_json::Value;
use std::path::Path;

/// Every value's path in a JSON document (as JSON pointers).
fn pointers(v: &Value, prefix: String, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = format!("{prefix}/{k}");
                out.push(p.clone());
                pointers(x, p, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate().take(8) {
                let p = format!("{prefix}/{i}");
                out.push(p.clone());
                pointers(x, p, out);
            }
        }
        _ => {}
    }
}

/// Replaces one value of `v` (at a random JSON pointer) by an extreme, mistyped or empty one;
/// returns what was done.
fn mutate_json(v: &mut Value, rng: &mut StdRng) -> String {
    let mut all = Vec::new();
    pointers(v, String::new(), &mut all);
    let at = all[rng.random_range(0..all.len())].clone();
    let replacement = match rng.random_range(0..9) {
        0 => Value::from(0),
        1 => Value::from(-1),
        2 => Value::from(u64::MAX),
        3 => Value::from(1e300),
        4 => Value::from("x"),
        5 => Value::Null,
        6 => Value::Array(vec![]),
        7 => Value::Object(Default::default()),
        _ => Value::from(1_000_000_000u64),
    };
    let what = format!("{at} set to {replacement}");
    *v.pointer_mut(&at).unwrap() = replacement;
    what
}

/// Mutates `dir/model.bpk` or `dir/policy.json`; returns what was done and the file's name.
fn corrupt(dir: &Path, rng: &mut StdRng) -> (String, &'static str) {
    if rng.random_bool(0.5) {
        let path = dir.join("model.bpk");
        let mut bytes = std::fs::read(&path).unwrap();
        let what = match rng.random_range(0..4) {
            0 => {
                let n = rng.random_range(0..bytes.len());
                bytes.truncate(n);
                format!("truncated to {n} bytes")
            }
            1 => {
                bytes.clear();
                "emptied".into()
            }
            2 => {
                bytes.extend((0..rng.random_range(1..4096)).map(|_| rng.random::<u8>()));
                "extended with garbage".into()
            }
            _ => {
                let k = rng.random_range(1..16);
                for _ in 0..k {
                    let i = rng.random_range(0..bytes.len());
                    bytes[i] ^= 1 << rng.random_range(0..8);
                }
                format!("{k} bits flipped")
            }
        };
        std::fs::write(&path, bytes).unwrap();
        (what, "model.bpk")
    } else {
        let path = dir.join("policy.json");
        let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let what = mutate_json(&mut v, rng);
        std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
        (what, "policy.json")
    }
}

#[test]
fn corrupted_policy_files_never_panic_and_are_refused_by_name() {
    let cases: u64 = std::env::var("CHEMOSWIM_FUZZ_FILE_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(400);
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/chain-forward");
    let root = std::env::temp_dir().join(format!("chemoswim-fuzz-files-{}", std::process::id()));
    std::panic::set_hook(Box::new(|_| {}));
    let (mut loaded, mut refused, mut bad) = (0, 0, Vec::new());
    for seed in 0..cases {
        let mut rng = StdRng::seed_from_u64(seed);
        let dir = root.join(format!("case-{seed}"));
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["model.bpk", "policy.json"] {
            std::fs::copy(shipped.join(f), dir.join(f)).unwrap();
        }
        let (what, file) = corrupt(&dir, &mut rng);
        let outcome = std::panic::catch_unwind(|| {
            chemoswim::hierarchy::train::Policy::load(&dir).map(|p| {
                let obs = vec![0.1f32; p.meta.observation_len];
                p.act(&obs, 1)
            })
        });
        match outcome {
            Err(p) => {
                let m = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
                bad.push(format!("seed {seed}: {file} {what}: panicked: {}", m.unwrap_or_default()))
            }
            Ok(Err(e)) if !e.to_string().contains(file) => {
                bad.push(format!("seed {seed}: {file} {what}: refused without naming the file: {e}"))
            }
            Ok(Err(_)) => refused += 1,
            Ok(Ok(_)) if file == "model.bpk" => {
                bad.push(format!("seed {seed}: {file} {what}: loaded although its checksum is in policy.json"))
            }
            Ok(Ok(a)) if a.iter().any(|x| !x.is_finite()) => {
                bad.push(format!("seed {seed}: {file} {what}: loaded, acts {a:?}"))
            }
            Ok(Ok(_)) => loaded += 1,
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
    let _ = std::panic::take_hook();
    eprintln!("{cases} corrupted policies: {loaded} loaded and act, {refused} refused by file, {} bad", bad.len());
    for b in bad.iter().take(30) {
        eprintln!("  {b}");
    }
    assert!(bad.is_empty(), "{} bad cases (first above)", bad.len());
}

/// A valid rate table for the N = 9 chain: a slow wave, rows every 0.1.
fn rate_table(rng: &mut StdRng) -> Vec<Vec<String>> {
    let mut rows = vec![std::iter::once("t".to_string()).chain((1..=9).map(|i| format!("r{i}"))).collect()];
    for k in 0..rng.random_range(1..12) {
        let t = 0.1 * k as f64;
        rows.push(
            std::iter::once(format!("{t}"))
                .chain((0..9).map(|i| format!("{:.4}", 0.3 * (t + i as f64).sin())))
                .collect(),
        );
    }
    rows
}

#[test]
fn corrupted_rate_files_never_panic_and_are_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("chemoswim-fuzz-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::panic::set_hook(Box::new(|_| {}));
    let (mut ran, mut refused, mut bad) = (0, 0, Vec::new());
    for seed in 0..300u64 {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut rows = rate_table(&mut rng);
        let r = rng.random_range(1..rows.len());
        let c = rng.random_range(0..10);
        let what = match rng.random_range(0..9) {
            0 => {
                rows[r][c] = ["nan", "inf", "-inf", "1e999", "x", "", "0x10"][rng.random_range(0..7)].into();
                format!("row {r} column {c} set to {:?}", rows[r][c])
            }
            1 => {
                rows[r].pop();
                format!("row {r} lost a column")
            }
            2 => {
                rows[r].push("0.1".into());
                format!("row {r} got a column")
            }
            3 => {
                rows[r][0] = "-5".into();
                format!("row {r} goes back in time")
            }
            4 => {
                rows.truncate(1);
                "only the header".into()
            }
            5 => {
                rows[r][c] = "1e300".into();
                format!("row {r} column {c} huge")
            }
            6 => {
                let dup = rows[r].clone();
                rows.insert(r, dup);
                format!("row {r} repeated")
            }
            _ => "unchanged".into(),
        };
        let mut text = rows.iter().map(|r| r.join(",")).collect::<Vec<_>>().join("\n");
        if what == "unchanged" && rng.random_bool(0.3) {
            // Cut anywhere.
            let cut = rng.random_range(0..text.len());
            text.truncate(cut);
        }
        let path = dir.join(format!("rates-{seed}.csv"));
        let mut bytes = text.into_bytes();
        if seed % 37 == 0 {
            bytes.extend([0xff, 0xfe, 0x00]);
        }
        std::fs::write(&path, &bytes).unwrap();
        let config = format!(
            "duration = 0.4\n[swimmer]\ntopology = \"chain\"\nhinges = 9\n[gait]\nkind = \"csv\"\npath = {:?}\n",
            path.display().to_string()
        );
        let outcome = std::panic::catch_unwind(|| {
            let c = chemoswim::tools::simulate::SimulateConfig::from_toml(&config).map_err(|e| e.to_string())?;
            chemoswim::tools::simulate::run(&c).map(|_| ()).map_err(|e| e.to_string())
        });
        match outcome {
            Err(_) => bad.push(format!("seed {seed}: {what}: panicked")),
            Ok(Err(e)) if !e.contains(&path.display().to_string()) => {
                bad.push(format!("seed {seed}: {what}: refused without naming the file: {e}"))
            }
            Ok(Err(_)) => refused += 1,
            Ok(Ok(())) => ran += 1,
        }
    }
    let _ = std::panic::take_hook();
    eprintln!("300 rate files: {ran} ran, {refused} refused by file, {} bad", bad.len());
    for b in bad.iter().take(20) {
        eprintln!("  {b}");
    }
    assert!(bad.is_empty(), "{} bad cases (first above)", bad.len());
}

fn run_options(
    runs: &Path,
    resume: Option<std::path::PathBuf>,
    max: Option<usize>,
) -> chemoswim::hierarchy::train::RunOptions {
    chemoswim::hierarchy::train::RunOptions {
        runs_dir: runs.to_path_buf(),
        resume,
        backend: chemoswim::env::EnvBackend::Cpu { threads: 1 },
        stop: std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false)),
        progress: false,
        max_iterations: max,
        extend_to: None,
        set: Vec::new(),
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let q = to.join(p.file_name().unwrap());
        if p.is_dir() { copy_dir(&p, &q) } else { std::fs::copy(&p, &q).map(|_| ()).unwrap() }
    }
}

/// Corrupts the latest checkpoint of `run` (iteration 4) or its pointer; returns what was done,
/// the file's name, and whether the change is consistent (`state.json` changed with its
/// checksum rewritten to match, as a faulty writer would leave it: a change within the
/// values' ranges is then indistinguishable from a real state and may be used).
fn corrupt_checkpoint(run: &Path, rng: &mut StdRng) -> (String, String, bool) {
    let ckpt = run.join("checkpoints/iter-0000004");
    match rng.random_range(0..10) {
        0 => {
            let text = ["", "iter-9999999", "../../etc", "iter-0000004\0junk", "\u{feff}"][rng.random_range(0..5)];
            std::fs::write(run.join("checkpoints/latest"), text).unwrap();
            (format!("latest set to {text:?}"), "latest".into(), false)
        }
        1 => {
            let f = ["state.json", "model.bpk", "optim.bpk"][rng.random_range(0..3)];
            std::fs::remove_file(ckpt.join(f)).unwrap();
            (format!("{f} removed"), f.into(), false)
        }
        2..=4 => {
            let f = ["model.bpk", "optim.bpk", "state.json"][rng.random_range(0..3)];
            let path = ckpt.join(f);
            let mut bytes = std::fs::read(&path).unwrap();
            let what = if rng.random_bool(0.5) {
                let n = rng.random_range(0..bytes.len());
                bytes.truncate(n);
                format!("truncated to {n} bytes")
            } else {
                let k = rng.random_range(1..8);
                for _ in 0..k {
                    let i = rng.random_range(0..bytes.len());
                    bytes[i] ^= 1 << rng.random_range(0..8);
                }
                format!("{k} bits flipped")
            };
            std::fs::write(&path, bytes).unwrap();
            (format!("{f} {what}"), f.into(), false)
        }
        _ => {
            let path = ckpt.join("state.json");
            let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let what = format!("state.json {}", mutate_json(&mut v, rng));
            let bytes = serde_json::to_vec(&v).unwrap();
            std::fs::write(&path, &bytes).unwrap();
            let consistent = rng.random_bool(0.5);
            if consistent {
                std::fs::write(ckpt.join("state.json.crc32"), format!("{:08x}\n", crc32fast::hash(&bytes))).unwrap();
            }
            (what, "state.json".into(), consistent)
        }
    }
}

#[test]
fn corrupted_checkpoints_never_panic_and_resume_or_are_refused_by_name() {
    use chemoswim::hierarchy::train::{TrainConfig, train};
    let cases: u64 =
        std::env::var("CHEMOSWIM_FUZZ_FILE_CASES").ok().and_then(|v| v.parse().ok()).map_or(300, |n: u64| n / 2);
    let root = std::env::temp_dir().join(format!("chemoswim-fuzz-ckpt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let cfg = TrainConfig::from_toml(&common::small_training("small", 6, 3), Path::new(".")).unwrap();
    // The pristine run: checkpoints at iterations 2 and 4, stopped after 4.
    let pristine = root.join("pristine");
    train(&cfg, &run_options(&pristine, None, Some(4))).unwrap();
    std::panic::set_hook(Box::new(|_| {}));
    let (mut latest, mut fell_back, mut refused, mut bad) = (0, 0, 0, Vec::new());
    for seed in 0..cases {
        let mut rng = StdRng::seed_from_u64(seed);
        let runs = root.join(format!("case-{seed}"));
        copy_dir(&pristine, &runs);
        let run = runs.join("small");
        let (what, file, consistent) = corrupt_checkpoint(&run, &mut rng);
        let outcome = std::panic::catch_unwind(|| train(&cfg, &run_options(&runs, Some(run.clone()), Some(1))));
        match outcome {
            Err(p) => {
                let m = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
                bad.push(format!("seed {seed}: {what}: panicked: {}", m.unwrap_or_default()))
            }
            Ok(Err(e)) if !e.to_string().contains(&file) && !e.to_string().contains("checkpoint") => {
                bad.push(format!("seed {seed}: {what}: refused without naming the file: {e}"))
            }
            Ok(Err(e)) => {
                refused += 1;
                if refused <= 5 {
                    eprintln!("refused, {what}: {e}");
                }
            }
            Ok(Ok(s)) => {
                // Resumed for one iteration: from the latest (5) or, passed over, the one before (3).
                match s.iterations {
                    5 => latest += 1,
                    3 => fell_back += 1,
                    n => bad.push(format!("seed {seed}: {what}: resumed to iteration {n}")),
                }
                if s.iterations == 5 && file != "latest" && !consistent {
                    bad.push(format!("seed {seed}: {what}: the corrupted checkpoint was used"));
                }
            }
        }
        std::fs::remove_dir_all(&runs).unwrap();
    }
    let _ = std::panic::take_hook();
    eprintln!(
        "{cases} corrupted checkpoints: {latest} resumed from the latest, {fell_back} from the one before, {refused} refused, {} bad",
        bad.len()
    );
    for b in bad.iter().take(30) {
        eprintln!("  {b}");
    }
    assert!(bad.is_empty(), "{} bad cases (first above)", bad.len());
    std::fs::remove_dir_all(&root).unwrap();
}
