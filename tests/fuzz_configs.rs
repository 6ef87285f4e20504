//! Fuzzed configs: every shipped config, mutated in many ways (one seed per case, printed on a
//! failure), goes through the path the commands take (parse, validate, build, one step), in
//! process: no case may panic or hang, and every refusal must name the key that was mutated.
//!
//! Each case mutates one key of one config: a number set to 0, -1, +-1e300, NaN or an infinity
//! (or a huge integer); any value given the wrong type; a key removed; an unknown key added;
//! an array emptied or made 10,000 entries long. The configs are first made cheap to build
//! (two swimmers, a coarse channel grid, one thread, a short simulation), which keeps every key
//! that the commands read. `CHEMOSWIM_FUZZ_CASES` sets the number of cases (default 10,000);
//! `CHEMOSWIM_FUZZ_SEED=S` runs case `S` alone and prints its mutated text.

use rand::{RngExt, SeedableRng, rngs::StdRng};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;
use toml::{Table, Value};

/// Which loader a shipped file goes through.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Scenario,
    Train,
    Simulate,
}

/// The shipped configs, made cheap to build (see the module doc).
fn shipped() -> Vec<(PathBuf, Kind, Table)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut out = Vec::new();
    let mut add = |dir: &Path, kind: Kind| {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml") && p.is_file())
            .collect();
        files.sort();
        for f in files {
            let mut t: Table = toml::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
            cheapen(kind, &mut t, f.parent().unwrap());
            out.push((f, kind, t));
        }
    };
    add(&root.join("scenarios"), Kind::Scenario);
    add(&root.join("skills"), Kind::Train);
    add(&root.join("chemotaxis"), Kind::Train);
    add(&root, Kind::Simulate);
    out
}

/// Two swimmers (groups of two in a shared fluid), a coarse channel grid, one thread, a short
/// simulation; a training config's scenario file inlined (so its keys are fuzzed too).
fn cheapen(kind: Kind, t: &mut Table, dir: &Path) {
    match kind {
        Kind::Scenario => cheapen_scenario(t),
        Kind::Train => {
            if let Some(Value::String(file)) = t.remove("scenario_file") {
                let text = std::fs::read_to_string(dir.join(file)).unwrap();
                t.insert("scenario".into(), Value::Table(toml::from_str(&text).unwrap()));
            }
            if let Some(Value::Table(s)) = t.get_mut("scenario") {
                cheapen_scenario(s);
            }
            t.insert("threads".into(), Value::Integer(1));
        }
        Kind::Simulate => {
            t.insert("duration".into(), Value::Float(0.4));
        }
    }
}

fn cheapen_scenario(s: &mut Table) {
    s.insert("batch".into(), Value::Integer(2));
    if let Some(Value::Table(sf)) = s.get_mut("shared_fluid") {
        sf.insert("group".into(), Value::Integer(2));
    }
    if let Some(Value::Table(ch)) = s.get_mut("channel") {
        let grid = ch.entry("grid").or_insert_with(|| Value::Table(Table::new()));
        if let Value::Table(g) = grid {
            for (k, v) in [("spacing", 0.4), ("gap_spacing", 0.1), ("tip_spacing", 0.05), ("box_margin", 2.0)] {
                g.insert(k.into(), Value::Float(v));
            }
            g.insert("tolerance".into(), Value::Float(1e-4));
        }
    }
}

/// A step of a path into a config: a key of a table or an index of an array.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

/// Every value's path (tables and arrays included).
fn paths(v: &Value, prefix: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    match v {
        Value::Table(t) => {
            for (k, x) in t {
                prefix.push(Step::Key(k.clone()));
                out.push(prefix.clone());
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                prefix.push(Step::Index(i));
                out.push(prefix.clone());
                paths(x, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

fn get_mut<'a>(v: &'a mut Value, path: &[Step]) -> &'a mut Value {
    path.iter().fold(v, |v, s| match (s, v) {
        (Step::Key(k), Value::Table(t)) => t.get_mut(k).unwrap(),
        (Step::Index(i), Value::Array(a)) => &mut a[*i],
        _ => unreachable!("paths come from the value"),
    })
}

/// The names a refusal may mention for a mutation at `path`: its last key, or the key of the
/// table or array holding it (a small inline value such as `start = { x, y, heading }` is
/// refused as a whole, and a table tagged by its `kind` is parsed as one value, so its
/// field's type error names the table).
fn keys_of(path: &[Step]) -> (String, Option<String>) {
    let mut keys = path.iter().rev().filter_map(|s| match s {
        Step::Key(k) => Some(k.clone()),
        Step::Index(_) => None,
    });
    (keys.next().unwrap_or_default(), keys.next())
}

/// One mutation of `config` drawn from `rng`: the text and the key a refusal should name.
fn mutate(config: &Table, rng: &mut StdRng) -> (String, (String, Option<String>), String) {
    let mut root = Value::Table(config.clone());
    let mut all = Vec::new();
    paths(&root, &mut Vec::new(), &mut all);
    let path = all[rng.random_range(0..all.len())].clone();
    let key = keys_of(&path);
    let op = rng.random_range(0..10);
    let what;
    match op {
        // Remove the key (or the array entry), or add an unknown key beside it.
        0 | 1 => {
            let (last, parent) = path.split_last().unwrap();
            let parent = get_mut(&mut root, parent);
            match (last, parent) {
                (Step::Key(k), Value::Table(t)) if op == 0 => {
                    t.remove(k);
                    what = format!("removed {k}");
                }
                (Step::Key(_), Value::Table(t)) => {
                    t.insert("bogus_key".into(), Value::Integer(1));
                    what = "added bogus_key".into();
                    return (toml::to_string(&root).unwrap(), ("bogus_key".into(), None), what);
                }
                (Step::Index(i), Value::Array(a)) => {
                    a.remove(*i);
                    what = format!("removed entry {i}");
                }
                _ => unreachable!(),
            }
        }
        // A number (or anything) replaced by an extreme or absurd number.
        2..=5 => {
            let v = get_mut(&mut root, &path);
            let numbers = [
                Value::Integer(0),
                Value::Integer(-1),
                Value::Integer(i64::MAX),
                Value::Float(0.0),
                Value::Float(-1.0),
                Value::Float(1e300),
                Value::Float(-1e300),
                Value::Float(f64::NAN),
                Value::Float(f64::INFINITY),
                Value::Float(f64::NEG_INFINITY),
            ];
            *v = numbers[rng.random_range(0..numbers.len())].clone();
            what = format!("set to {v:?}");
        }
        // The wrong type.
        6 | 7 => {
            let v = get_mut(&mut root, &path);
            let others = [
                Value::String("x".into()),
                Value::Boolean(true),
                Value::Array(vec![]),
                Value::Table(Table::new()),
                Value::Integer(3),
            ];
            *v = others[rng.random_range(0..others.len())].clone();
            what = format!("set to {v}");
        }
        // Arrays emptied or made huge (on the path's nearest array, if any).
        _ => {
            let v = get_mut(&mut root, &path);
            match v {
                Value::Array(a) if !a.is_empty() && op == 8 => {
                    let first = a[0].clone();
                    a.resize(10_000, first);
                    what = "made 10,000 long".into();
                }
                Value::Array(a) => {
                    a.clear();
                    what = "emptied".into();
                }
                other => {
                    *other = Value::Array(vec![Value::Float(f64::NAN); 3]);
                    what = "set to [nan, nan, nan]".into();
                }
            }
        }
    }
    (toml::to_string(&root).unwrap(), key, what)
}

/// What a case came to.
enum Outcome {
    Accepted,
    Refused(String),
}

/// The commands' path for one config text.
fn run_case(kind: Kind, text: &str, dir: &Path) -> Outcome {
    use chemoswim::env::{EnvBackend, Scenario};
    use chemoswim::hierarchy::train::{TrainConfig, TrainEnv};
    let refused = |e: String| Outcome::Refused(e);
    match kind {
        Kind::Scenario => {
            let s = match Scenario::from_toml(text) {
                Ok(s) => s,
                Err(e) => return refused(e),
            };
            let mut env = match s.build_cpu(1) {
                Ok(e) => e,
                Err(e) => return refused(e.to_string()),
            };
            let n = env.swimmer().shape_len();
            match env.step(&vec![0.3; s.batch * n]) {
                Ok(_) => Outcome::Accepted,
                Err(e) => refused(e.to_string()),
            }
        }
        Kind::Train => {
            let c = match TrainConfig::from_toml(text, dir) {
                Ok(c) => c,
                Err(e) => return refused(e),
            };
            let mut env = match TrainEnv::build(&c, &EnvBackend::Cpu { threads: 1 }) {
                Ok(e) => e,
                Err(e) => return refused(e.to_string()),
            };
            let rl = env.rl();
            let width = rl.action_space().width();
            match rl.step(&vec![0.0; rl.batch() * width]) {
                Ok(_) => Outcome::Accepted,
                Err(e) => refused(e.to_string()),
            }
        }
        Kind::Simulate => {
            let c = match chemoswim::tools::simulate::SimulateConfig::from_toml(text) {
                Ok(c) => c,
                Err(e) => return refused(e),
            };
            if c.duration > 1.0 {
                // A long but valid simulation: accepted (running it is not the point here).
                return Outcome::Accepted;
            }
            match chemoswim::tools::simulate::run(&c) {
                Ok(_) => Outcome::Accepted,
                Err(e) => refused(e.to_string()),
            }
        }
    }
}

#[test]
fn mutated_shipped_configs_never_panic_and_every_refusal_names_its_key() {
    let number = |name: &str| std::env::var(name).ok().and_then(|v| v.parse::<u64>().ok());
    let single = number("CHEMOSWIM_FUZZ_SEED");
    let (first, cases) = match single {
        Some(seed) => (seed, 1),
        None => (0, number("CHEMOSWIM_FUZZ_CASES").unwrap_or(10_000) as usize),
    };
    let configs = shipped();
    // Panics are caught and counted; keep their messages off the test's output (a single case
    // shows its panic).
    if single.is_none() {
        std::panic::set_hook(Box::new(|_| {}));
    }
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(4);
    let (done_tx, done_rx) = mpsc::channel::<(u64, String, Result<Outcome, String>)>();
    let next = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(first));
    let configs = std::sync::Arc::new(configs);
    for _ in 0..workers {
        let (tx, next, configs) = (done_tx.clone(), next.clone(), configs.clone());
        std::thread::spawn(move || {
            loop {
                let seed = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if seed >= first + cases as u64 {
                    return;
                }
                let mut rng = StdRng::seed_from_u64(seed);
                let (file, kind, config) = &configs[rng.random_range(0..configs.len())];
                let (text, key, what) = mutate(config, &mut rng);
                if single.is_some() {
                    eprintln!("case {seed}, {}:\n{text}", file.display());
                }
                let label = format!("{} ({} {what})", file.file_name().unwrap().to_string_lossy(), key.0);
                let dir = file.parent().unwrap().to_path_buf();
                let outcome = std::panic::catch_unwind(|| run_case(*kind, &text, &dir)).map_err(|p| {
                    p.downcast_ref::<String>()
                        .cloned()
                        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_default()
                });
                let outcome = match outcome {
                    Ok(Outcome::Refused(m))
                        if !(m.contains(&key.0) || key.1.as_ref().is_some_and(|p| m.contains(p))) =>
                    {
                        Err(format!("refused without naming `{}` or `{}`: {m}", key.0, key.1.as_deref().unwrap_or("")))
                    }
                    Ok(o) => Ok(o),
                    Err(p) => Err(format!("panicked: {p}")),
                };
                if tx.send((seed, label, outcome)).is_err() {
                    return;
                }
            }
        });
    }
    drop(done_tx);
    let (mut accepted, mut refused, mut bad) = (0usize, 0usize, Vec::new());
    let started = std::time::Instant::now();
    for _ in 0..cases {
        // A case that takes this long is a hang (its worker is left behind; the others go on).
        match done_rx.recv_timeout(Duration::from_secs(60)) {
            Ok((_, _, Ok(Outcome::Accepted))) => accepted += 1,
            Ok((_, _, Ok(Outcome::Refused(_)))) => refused += 1,
            Ok((seed, label, Err(why))) => bad.push(format!("seed {seed}: {label}: {why}")),
            Err(_) => {
                bad.push("a case ran for more than 60 s (a hang)".into());
                break;
            }
        }
    }
    let _ = std::panic::take_hook();
    eprintln!(
        "{} cases in {:.1} s over {} configs: {accepted} accepted, {refused} refused by name, {} bad",
        accepted + refused + bad.len(),
        started.elapsed().as_secs_f64(),
        configs.len(),
        bad.len()
    );
    for b in bad.iter().take(40) {
        eprintln!("  {b}");
    }
    assert!(bad.is_empty(), "{} bad cases (first above)", bad.len());
}

#[test]
fn a_refused_config_file_is_named_with_its_key() {
    // The commands read files through one reader, which puts the file's path before the
    // loader's message (which names the key, as above).
    let dir = std::env::temp_dir().join(format!("chemoswim-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let bad = |from: &Path, old: &str, new: &str| {
        let text = std::fs::read_to_string(from).unwrap();
        assert!(text.contains(old), "{}: {old}", from.display());
        let path = dir.join(from.file_name().unwrap());
        std::fs::write(&path, text.replacen(old, new, 1)).unwrap();
        path
    };
    let s = bad(&root.join("scenarios/static-source-chain.toml"), "hinges = 9", "hinges = 99999");
    let e = chemoswim::env::Scenario::read(&s).unwrap_err().to_string();
    assert!(e.contains(&s.display().to_string()) && e.contains("hinges"), "{e}");
    let t = bad(&root.join("chemotaxis/chain-static-paper.toml"), "threads = 2", "threads = 0");
    let e = chemoswim::hierarchy::train::TrainConfig::from_file(&t).unwrap_err().to_string();
    assert!(e.contains(&t.display().to_string()) && e.contains("threads"), "{e}");
    let m = bad(&root.join("simulate-chain-purcell.toml"), "duration = 40.0", "duration = nan");
    let e = chemoswim::tools::simulate::SimulateConfig::from_file(&m).unwrap_err().to_string();
    assert!(e.contains(&m.display().to_string()) && e.contains("duration"), "{e}");
}
