//! Fuzzed command lines: every subcommand's valid arguments with one of them mutated (a value
//! made 0, -1, NaN, an infinity, huge, empty or not a number; a flag dropped, doubled or
//! unknown), one seed per case, run as a user would (in a scratch folder, stopped after a few
//! seconds if it goes on): no case panics, and every refusal says what is wrong.

use rand::{RngExt, SeedableRng, rngs::StdRng};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A run's valid arguments per subcommand (absolute paths into the source tree).
fn bases(scratch: &Path) -> Vec<Vec<String>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let at = |p: &str| root.join(p).display().to_string();
    let small = scratch.join("small.toml");
    std::fs::write(
        &small,
        "name = \"small\"\niterations = 2\nseed = 3\nthreads = 1\ncheckpoint_every = 1\n[scenario]\nname = \"s\"\n\
         batch = 2\n[scenario.swimmer]\ntopology = \"chain\"\nhinges = 5\n[ppo]\nrollout_steps = 4\nminibatch = 4\n\
         epochs = 1\n[net]\nhidden = [8]\n",
    )
    .unwrap();
    let words = |s: &str| s.split_whitespace().map(String::from).collect::<Vec<_>>();
    let with = |mut v: Vec<String>, extra: &[String]| {
        v.extend_from_slice(extra);
        v
    };
    vec![
        words(
            "kinematics --swimmer chain --hinges 5 --theta 0.1,0.2,0.3,0.2,0.1 --rates 0.5,-0.5,0.5,-0.5,0.5 --heading 0.3 --format json",
        ),
        words("kinematics --swimmer ring --hinges 6 --medium brinkman --alpha 2 --format text"),
        with(
            words("simulate --format json --config"),
            &[at("configs/simulate-chain-purcell.toml"), "--output".into(), "sim".into()],
        ),
        with(words("train --iterations 2 --runs runs --config"), &[small.display().to_string()]),
        words("plot runs/small"),
        with(words("eval-skill --steps 24 --warmup 0 --format json --policy"), &[at("policies/chain-forward")]),
        with(
            words("eval --samples 2 --chunk 1 --resume --seed 3 --threads 1 --format json --output ev --scenario"),
            &[at("configs/scenarios/static-source-chain.toml"), "--policy".into(), at("policies/chain-chemotaxis")],
        ),
        with(
            words(
                "sweep --param flow.speed --values 0.01,0.02 --samples 2 --chunk 1 --resume --threads 1 --output sw --scenario",
            ),
            &[at("configs/scenarios/vortex-chain.toml")],
        ),
        words("bench --swimmer chain --hinges 9 --batch 2 --threads 1 --steps 2 --repeats 1 --format json"),
    ]
}

/// One mutation of `args` (never of the subcommand itself).
fn mutate(args: &[String], rng: &mut StdRng) -> (Vec<String>, String) {
    let mut a = args.to_vec();
    let values: Vec<usize> = (1..a.len()).filter(|&i| !a[i].starts_with("--")).collect();
    let flags: Vec<usize> = (1..a.len()).filter(|&i| a[i].starts_with("--")).collect();
    match rng.random_range(0..6) {
        0..=2 if !values.is_empty() => {
            let i = values[rng.random_range(0..values.len())];
            let new = ["0", "-1", "nan", "inf", "-inf", "1e300", "18446744073709551616", "", "x", "0.5", ",", "1,,2"]
                [rng.random_range(0..12)];
            let what = format!("{} {:?} -> {new:?}", a[i - 1], a[i]);
            a[i] = new.into();
            (a, what)
        }
        3 if !flags.is_empty() => {
            let i = flags[rng.random_range(0..flags.len())];
            let what = format!("dropped {}", a[i]);
            let takes_value = i + 1 < a.len() && !a[i + 1].starts_with("--");
            a.drain(i..if takes_value { i + 2 } else { i + 1 });
            (a, what)
        }
        4 if !flags.is_empty() => {
            let i = flags[rng.random_range(0..flags.len())];
            let twice: Vec<String> = a[i..(i + 2).min(a.len())].to_vec();
            let what = format!("doubled {}", a[i]);
            a.extend(twice);
            (a, what)
        }
        _ => {
            a.push("--no-such-flag".into());
            (a, "added --no-such-flag".into())
        }
    }
}

#[test]
fn mutated_command_lines_never_panic_and_refusals_say_why() {
    let scratch = std::env::temp_dir().join(format!("chemoswim-fuzz-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let bases = bases(&scratch);
    let cases: u64 = std::env::var("CHEMOSWIM_FUZZ_CLI_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(180);
    let (mut ran, mut refused, mut stopped, mut bad) = (0, 0, 0, Vec::new());
    // The valid command lines first (so `plot` finds the run `train` wrote), then mutations.
    let mut lines: Vec<(String, Vec<String>)> = bases.iter().map(|b| ("unchanged".to_string(), b.clone())).collect();
    for seed in 0..cases {
        let mut rng = StdRng::seed_from_u64(seed);
        let base = &bases[rng.random_range(0..bases.len())];
        let (args, what) = mutate(base, &mut rng);
        lines.push((format!("seed {seed}: {what}"), args));
    }
    for (label, args) in &lines {
        let mut child = Command::new(env!("CARGO_BIN_EXE_chemoswim"))
            .args(args)
            .current_dir(&scratch)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let start = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break Some(s);
            }
            if start.elapsed() > Duration::from_secs(4) {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let mut err = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
        let line = args.join(" ");
        match status {
            None => stopped += 1,
            Some(_) if err.contains("panicked") => bad.push(format!("{label}: panicked: {line}\n{err}")),
            Some(s) if s.success() => ran += 1,
            Some(s) if s.code() == Some(101) => bad.push(format!("{label}: exit 101: {line}\n{err}")),
            Some(_) if err.trim().is_empty() => bad.push(format!("{label}: failed without a message: {line}")),
            Some(_) => refused += 1,
        }
        if label == "unchanged" && status.is_some_and(|s| !s.success()) {
            bad.push(format!("the valid command line failed: {line}\n{err}"));
        }
    }
    eprintln!(
        "{} command lines: {ran} ran, {stopped} still running after 4 s (stopped), {refused} refused with a message, {} bad",
        lines.len(),
        bad.len()
    );
    for b in bad.iter().take(20) {
        eprintln!("  {b}");
    }
    assert!(bad.is_empty(), "{} bad cases (first above)", bad.len());
}
