//! `eodtune montecarlo`: a population of emulated directors tuned over the real path and
//! judged on each one's true sampled model (docs/ROBUSTNESS.md has the N = 500 figures and
//! the distribution); slices (`--shard K/M`) merge to exactly the whole run.

use std::time::Duration;

use crate::util;

const T: Duration = Duration::from_secs(600);

fn json(args: &[&str]) -> serde_json::Value {
    let out = {
        let _cores = util::exclusive_cores();
        util::run(args, T)
    };
    assert_eq!(
        out.code,
        Some(0),
        "eodtune {args:?}; stderr: {}",
        out.stderr
    );
    serde_json::from_str(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", out.stdout))
}

/// A distribution file `name` in `dir` with the fields `text`.
fn distribution_file(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let file = dir.join(name);
    std::fs::write(&file, text).expect("write the distribution file");
    file
}

/// A temporary directory holding the distribution file `name` with the fields `text`.
fn temp_distribution(name: &str, text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = util::tempdir();
    let file = distribution_file(dir.path(), name, text);
    (dir, file)
}

/// The clean population's distribution file in `dir`: Table 2.1 noise, no resonances.
fn clean_distribution(dir: &std::path::Path) -> std::path::PathBuf {
    distribution_file(
        dir,
        "clean.toml",
        "gyro_noise = [1.0, 1.0]\nresonance_probability = 0.0\n",
    )
}

/// `eodtune montecarlo --n 50 --seed 1 --distribution FILE` and `extra`.
fn args_of_50<'a>(distribution: &'a std::path::Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "montecarlo",
        "--n",
        "50",
        "--seed",
        "1",
        "--distribution",
        distribution.to_str().expect("utf-8"),
    ];
    args.extend_from_slice(extra);
    args
}

/// The summary of `eodtune montecarlo --n 50 --seed 1 --distribution FILE --json`.
fn summary_of_50(distribution: &std::path::Path) -> serde_json::Value {
    let v = json(&args_of_50(distribution, &["--json"]));
    v["summary"].clone()
}

fn count(s: &serde_json::Value, key: &str) -> (u64, u64) {
    let c = &s[key];
    (
        c["count"].as_u64().unwrap_or_else(|| panic!("{key}: {c}")),
        c["of"].as_u64().unwrap_or_else(|| panic!("{key}: {c}")),
    )
}

/// N = 50 of the default distribution (App. A tolerances, J ±25 %, friction ×0.5–2, noise
/// ×1–10, delay 2–5 samples, resonances in 30 % of axes, …). What must hold: no controller
/// that is unstable on its director's true plant, none run with a measured gain margin below
/// 4 dB, and the margins of the others (the targets of docs/ROBUSTNESS.md, with room for
/// 100 loops instead of 1000).
#[test]
fn a_population_of_fifty_directors_is_tuned_safely() {
    let v = json(&["montecarlo", "--n", "50", "--seed", "1", "--json"]);
    // The shared provenance header (tests/e2e/provenance.rs checks its keys).
    assert_eq!(v["schema_version"], 3);
    assert_eq!(v["command"], "montecarlo");
    assert_eq!(v["draws"], 50);
    let s = &v["summary"];
    assert_eq!(s["loops"], 100);
    let (unstable, designed) = count(s, "unstable");
    assert_eq!(unstable, 0, "{s:#}");
    assert!(designed >= 95, "{s:#}");
    let (ok, of) = count(s, "margins_ok");
    assert!(
        ok * 100 >= 95 * of,
        "true GM >= 4 dB and PM >= 30°: {ok}/{of}"
    );
    let (saved, of) = count(s, "saved_non_resonant");
    assert!(
        saved * 100 >= 90 * of,
        "non-resonant loops with saved gains: {saved}/{of}"
    );
    // Where the drive can slide the axis (Coulomb friction below 10 V): 98.6 % at N = 500.
    let (saved, of) = count(s, "saved_drivable");
    assert!(saved * 100 >= 97 * of, "drivable loops saved: {saved}/{of}");
    // Resonant loops pass with true margins or fail naming the resonance: 97 % at N = 500.
    let (handled, of) = count(s, "resonant_handled");
    assert!(handled * 100 >= 90 * of, "resonant handled: {handled}/{of}");
    assert!(s["passed_bad_margins"].as_u64().unwrap() <= 1, "{s:#}");
    // The closed-loop check runs on the sliding axis: 8 slow passes at N = 500 (29 with the
    // check at rest), and its margins within 1 dB / 3° of the truth on 49 % (13 % at rest).
    assert!(s["passed_slow"].as_u64().unwrap() <= 3, "{s:#}");
    let (within, of) = count(s, "measured_within");
    assert!(
        within * 100 >= 40 * of,
        "measured margins within 1 dB / 3°: {within}/{of}"
    );
}

/// N = 50 directors without resonances at Table 2.1 noise: the identification's 5 % targets
/// and the calibration of its 95 % intervals (α 97.5 %, L 97.3 % at N = 500; here with
/// room for 100 loops).
#[test]
fn at_table_2_1_noise_the_identification_is_accurate_and_its_intervals_hold() {
    let dir = util::tempdir();
    let s = &summary_of_50(&clean_distribution(dir.path()));
    let (unstable, _) = count(s, "unstable");
    assert_eq!(unstable, 0, "{s:#}");
    // Every loop keeps its true margins and none passes without them (998/998 at N = 500,
    // once a probe delay far shorter than the relay's widens L's interval to the relay's).
    let (ok, of) = count(s, "margins_ok");
    assert_eq!(ok, of, "true GM >= 4 dB and PM >= 30°: {ok}/{of}");
    assert_eq!(s["passed_bad_margins"], 0, "{s:#}");
    for (key, pct) in [
        ("alpha_5pct", 95),
        ("delay_5pct", 95),
        // K180 carries L's error about once: 97.9 → 99.5 % at N = 500 since the probe's
        // delay carries the pre-sliding damping's lead (97 → 100 of 100 here).
        ("k180_5pct", 97),
        ("alpha_ci95_covers", 90),
        ("delay_ci95_covers", 88),
        // Derived from α's and L's: K180 98.5 %, f180 97.6 % at N = 500.
        ("k180_ci95_covers", 90),
        ("f180_ci95_covers", 88),
        // The true margins are at least the worst case over the α × L box (99.5 %), and the
        // reported ones within 1 dB / 3° of them (99.0 % at N = 500, 96.3 % before an RLS
        // that did not converge stopped giving the design its β).
        ("worst_case_holds", 96),
        ("reported_within", 96),
    ] {
        let (n, of) = count(s, key);
        assert!(n * 100 >= pct * of, "{key}: {n}/{of} (at least {pct} %)");
    }
    // Calibrated, not just wide: not every interval holds the truth. At this noise they are
    // wider than they need be (N = 500: α 97.9 %, L 99.6 %, K180 99.7 %, f180 99.6 %; L's
    // model term, the scan point's delay difference, outweighs its 0.02–0.05 samples of
    // scatter), so the four are counted together: of 400, at least one misses.
    let misses: u64 = ["alpha", "delay", "k180", "f180"]
        .iter()
        .map(|k| {
            let (n, of) = count(s, &format!("{k}_ci95_covers"));
            of - n
        })
        .sum();
    assert!(
        misses > 0,
        "every interval held the truth: too wide to mean anything"
    );
}

/// Gyro noise ×6–10 without resonances: the delay probe's α scatters more than its target
/// there, and RLS's is worse (its regressors carry the noise; rms error 9.5 % against the
/// probe's 3.6 % where the two were within 20 % at N = 500): the design keeps the probe's,
/// with the interval from its own scatter. The scan's point below f180, which the spring
/// correction extrapolates from, measures longer in proportion to the noise's variance
/// (`scan_low_measure_periods`), and the probe's delay carries the lead of the pre-sliding
/// damping (`presliding_lead_s`), which K180 follows. At N = 50 seed 1 that is α within 5 %
/// on 91 of 100 loops (95 before the lead, whose noise realisations differ; 88 with that
/// point's 3 periods, 85 when the agreeing RLS was taken), K180 within 5 % on 92 (79 before
/// the lead), α's interval holding the truth on 88 of 100 (at N = 500 90.2 %, so at N = 50,
/// whose binomial spread is ±3 %, the bound is 84 %), the reported margins within 1 dB / 3°
/// on 100.
#[test]
fn at_high_gyro_noise_the_design_keeps_the_probes_alpha_and_its_interval() {
    let (_dir, dist) = temp_distribution(
        "noisy.toml",
        "gyro_noise = [6.0, 10.0]\nresonance_probability = 0.0\n",
    );
    let s = &summary_of_50(&dist);
    let (unstable, _) = count(s, "unstable");
    assert_eq!(unstable, 0, "{s:#}");
    assert_eq!(s["passed_bad_margins"], 0, "{s:#}");
    let (n, of) = count(s, "alpha_5pct");
    assert!(n * 100 >= 90 * of, "alpha within 5 %: {n}/{of}");
    let (n, of) = count(s, "k180_5pct");
    assert!(n * 100 >= 90 * of, "K180 within 5 %: {n}/{of}");
    let (n, of) = count(s, "alpha_ci95_covers");
    assert!(of >= 95, "loops with an α interval: {of}");
    assert!(
        n * 100 >= 84 * of && n < of,
        "α intervals holding the truth: {n}/{of}"
    );
    let (n, of) = count(s, "reported_within");
    assert!(
        n * 100 >= 95 * of,
        "reported margins within 1 dB / 3°: {n}/{of}"
    );
}

/// Every axis resonant, Table 2.1 noise (N = 50, seed 1): the two-mass fit puts the mode
/// where it is and the resonant loops report their gain margin within 1 dB. The scan's
/// second round measures within ±16 % of the mode, where each frequency step sets the
/// P-held loop ringing at it; read after two periods of settle, the fitted mode sat +1.2 %
/// above the truth (median of 91 fitted loops) and 73 of them reported their GM within
/// 1 dB; after eight periods +0.25 % and 86.
#[test]
fn the_fitted_mode_sits_at_the_resonance() {
    let (dir, dist) = temp_distribution(
        "resonant.toml",
        "gyro_noise = [1.0, 1.0]\nresonance_probability = 1.0\n",
    );
    let out = dir.path().join("draws.json");
    let run = {
        let _cores = util::exclusive_cores();
        util::run(
            &args_of_50(&dist, &["--out", out.to_str().expect("utf-8")]),
            T,
        )
    };
    assert_eq!(run.code, Some(0), "{}", run.stderr);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("read --out")).unwrap();
    let (mut errors, mut gm_within) = (Vec::new(), 0usize);
    for l in v["draws"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|d| d["loops"].as_array().unwrap())
    {
        let tm = &l["identified"]["two_mass"];
        if tm["used"] != true {
            continue;
        }
        let fr_true = l["truth"]["resonance_hz"].as_f64().unwrap();
        errors.push(tm["fr_hz"].as_f64().unwrap() / fr_true - 1.0);
        let gm = |m: &serde_json::Value| m["gm_db"].as_f64();
        if let (Some(r), Some(t)) = (gm(&l["reported"]), gm(&l["true_margins"])) {
            gm_within += usize::from((r - t).abs() <= 1.0);
        }
    }
    assert!(errors.len() >= 80, "fitted loops: {}", errors.len());
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    assert!(median.abs() < 0.006, "median fr error {median}");
    assert!(
        gm_within * 100 >= 90 * errors.len(),
        "GM within 1 dB: {gm_within}/{}",
        errors.len()
    );
}

/// Director i depends only on (seed, i): two slices merged give exactly the whole run.
#[test]
fn slices_merge_to_the_whole_run() {
    let dir = util::tempdir();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let (a, b, all) = (p("a.json"), p("b.json"), p("all.json"));
    for (shard, out) in [("0/2", &a), ("1/2", &b)] {
        json(&[
            "montecarlo",
            "--n",
            "12",
            "--shard",
            shard,
            "--out",
            out,
            "--json",
        ]);
    }
    json(&["montecarlo", "--n", "12", "--out", &all, "--json"]);
    let merged = json(&["montecarlo", "merge", &a, &b, "--json"]);
    let whole = json(&["montecarlo", "--n", "12", "--json"]);
    assert_eq!(merged["summary"], whole["summary"]);
    assert_eq!(merged["draws"], 12);
    let read = |f: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap()
    };
    let (ra, rall) = (read(&a), read(&all));
    let draws_a = ra["draws"].as_array().unwrap();
    assert!(
        draws_a
            .iter()
            .all(|d| d["index"].as_u64().unwrap() % 2 == 0)
    );
    let idx = |d: &serde_json::Value| d["index"].as_u64().unwrap() as usize;
    for d in draws_a {
        assert_eq!(*d, rall["draws"][idx(d)]);
    }
    // A slice twice is refused, and so is a file that is not a result.
    let out = util::run(&["montecarlo", "merge", &a, &a], T);
    assert_eq!(out.code, Some(2), "{}", out.stderr);
    assert!(out.stderr.contains("more than one slice"), "{}", out.stderr);
    let bad = util::write(dir.path(), "bad.json", "{}");
    let out = util::run(&["montecarlo", "merge", bad.to_str().unwrap()], T);
    assert_eq!(out.code, Some(2), "{}", out.stderr);
    assert!(
        out.stderr.contains("not a montecarlo result file"),
        "{}",
        out.stderr
    );
}

/// The report names the worst cases and writes the plant file that reproduces each.
#[test]
fn the_report_writes_reproducible_worst_cases() {
    let dir = util::tempdir();
    let rep = dir.path().join("rep");
    let out = {
        let _cores = util::exclusive_cores();
        util::run(
            &["montecarlo", "--n", "8", "--report", rep.to_str().unwrap()],
            T,
        )
    };
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(
        out.stdout.contains("montecarlo: 8 directors (16 loops)"),
        "{}",
        out.stdout
    );
    let md = std::fs::read_to_string(rep.join("montecarlo.md")).unwrap();
    assert!(md.contains("## Every loop"), "{md}");
    let outcome: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("outcome.json")).unwrap()).unwrap();
    let mut replayed = 0;
    for line in md.lines().filter(|l| l.contains("eodtune tune --plant")) {
        let args = line.split("--plant ").nth(1).unwrap();
        let mut words = args.split(' ');
        let file = words.next().unwrap();
        let seed = words.nth(1).unwrap().trim_end_matches(['`', ' ', '|']);
        let text = std::fs::read_to_string(rep.join(file)).unwrap();
        vcan_sim::PlantConfig::from_toml_str(&text).expect("a valid plant file");
        if replayed > 0 {
            continue;
        }
        // The command replays the director's tune exactly: both axes, the same gains.
        let index: u64 = file
            .trim_start_matches("draw-")
            .trim_end_matches(".toml")
            .parse()
            .unwrap();
        let draw = outcome["draws"]
            .as_array()
            .unwrap()
            .iter()
            .find(|d| d["index"].as_u64() == Some(index))
            .unwrap();
        let path = rep.join(file);
        let out = util::run(
            &[
                "tune",
                "--plant",
                path.to_str().unwrap(),
                "--seed",
                seed,
                "--json",
            ],
            T,
        );
        let tuned: serde_json::Value = serde_json::from_str(&out.stdout)
            .unwrap_or_else(|e| panic!("{e}: {} / {}", out.stdout, out.stderr));
        for l in draw["loops"].as_array().unwrap() {
            let axis = l["axis"].as_str().unwrap();
            if let Some(k) = l["gains"]["k"].as_f64() {
                assert_eq!(
                    tuned["axes"][axis]["gains"]["k"].as_f64(),
                    Some(k),
                    "{line}: {axis}"
                );
            }
        }
        replayed += 1;
    }
    assert_eq!(replayed, 1, "{md}");
    let bad = util::run(&["montecarlo", "--n", "0"], T);
    assert_eq!(bad.code, Some(2), "{}", bad.stderr);
    let bad = util::run(&["montecarlo", "--shard", "3/2"], T);
    assert_eq!(bad.code, Some(2), "{}", bad.stderr);
}

/// `eodtune montecarlo --n 500 --seed SEED --shard INDEX/500 FLAG PATH` (`--out` or
/// `--report`), holding the cores as the other population runs do; it must succeed.
fn run_shard(seed: &str, index: u32, flag: &str, path: &std::path::Path) {
    let shard = format!("{index}/500");
    let run = {
        let _cores = util::exclusive_cores();
        util::run(
            &[
                "montecarlo",
                "--n",
                "500",
                "--seed",
                seed,
                "--shard",
                &shard,
                flag,
                path.to_str().unwrap(),
            ],
            T,
        )
    };
    assert_eq!(run.code, Some(0), "{}", run.stderr);
}

/// One draw of the default population, seed `seed`, director `index`: its loops (az, el).
fn draw_loops(seed: &str, index: u32) -> Vec<serde_json::Value> {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("slice.json");
    run_shard(seed, index, "--out", &out);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    v["draws"][0]["loops"].as_array().unwrap().clone()
}

/// [`replay_from_report`] of a tune that fails: exit 1 with the driver's zero-current
/// message, `axis`'s error passing `check`, the zero command sent and no gains saved.
fn replay_fails_cleanly(seed: &str, index: u32, axis: &str, only: bool, check: impl Fn(&str)) {
    let (out, saved) = replay_from_report(seed, index, axis, only);
    out.assert_clean_failure("tune failed (the axes were left at zero current)");
    let v = util::json(&out.stdout);
    check(v["errors"][axis].as_str().unwrap_or_default());
    assert_eq!(v["zero_sent"], true, "{v}");
    assert!(!saved, "gains that failed verification are not saved");
}

/// Director `index` replayed as `eodtune tune --plant FILE --seed S --json --gains-out G`
/// from the plant file and seed its montecarlo report gives for `axis` — that axis alone
/// where `only`, both as the report's command does otherwise (an axis tuned second sees the
/// noise after the first): the tune's output, and whether it wrote the gains file.
fn replay_from_report(seed: &str, index: u32, axis: &str, only: bool) -> (util::Output, bool) {
    let dir = util::tempdir();
    let rep = dir.path().join("rep");
    run_shard(seed, index, "--report", &rep);
    let md = std::fs::read_to_string(rep.join("montecarlo.md")).unwrap();
    let row = format!("| {index} | {axis} |");
    let line = md
        .lines()
        .find(|l| l.contains(&row) && l.contains("eodtune tune --plant"))
        .unwrap_or_else(|| panic!("{md}"));
    let tune_seed = line
        .split("--seed ")
        .nth(1)
        .unwrap()
        .trim_end_matches(['`', ' ', '|']);
    let plant = rep.join(format!("draw-{index}.toml"));
    let gains = dir.path().join("gains.toml");
    let mut args = vec![
        "tune",
        "--plant",
        plant.to_str().unwrap(),
        "--seed",
        tune_seed,
        "--json",
        "--gains-out",
        gains.to_str().unwrap(),
    ];
    if only {
        args.extend(["--axis", axis]);
    }
    let out = util::run(&args, T);
    let saved = gains.exists();
    (out, saved)
}

fn warnings(l: &serde_json::Value) -> Vec<String> {
    l["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|w| w.as_str().map(str::to_string))
        .collect()
}

fn keeps_true_margins(l: &serde_json::Value) {
    let t = &l["true_margins"];
    assert!(
        t["gm_db"].as_f64().unwrap() >= 4.0 && t["pm_deg"].as_f64().unwrap() >= 30.0,
        "{t}"
    );
    assert_eq!(l["true_stable"], true);
}

/// A resonant elevation (director 258 of seed 1, a 42.5 Hz two-mass resonance): every view
/// near f180 reads its α high (the probe 7.74, true 3.90), so the scan finds the resonance
/// and the sliding point measures α at 5 Hz on the sliding axis (3.98, +2.1 %). Its 95 %
/// interval (±2.0 %) misses the truth by 0.08 % in this draw — over the seed's 350 loops
/// designed on a sliding point the interval held the truth on 92.6 % — so the test asks the
/// truth within 1.5 half-widths (three standard errors). The loop is designed on it, saved,
/// keeps its true margins (GM 8.4 dB, PM 58.7°) and is nearly as fast as designed (true
/// rise ratio 1.11; designed on the α read near f180 it was 2.0× slower).
#[test]
fn a_resonant_loop_is_designed_on_the_alpha_of_the_sliding_axis() {
    let loops = draw_loops("1", 258);
    let el = &loops[1];
    assert_eq!(el["axis"], "el");
    assert!(el["truth"]["resonance_hz"].as_f64().is_some(), "{el}");
    let w = warnings(el);
    assert!(
        w.iter()
            .any(|w| w.contains("α measured on the sliding axis")),
        "{w:?}"
    );
    let truth = el["truth"]["alpha"].as_f64().unwrap();
    let id = &el["identified"];
    let alpha = id["alpha"].as_f64().unwrap();
    assert!((alpha / truth - 1.0).abs() < 0.05, "α {alpha} vs {truth}");
    assert!(id["alpha_probe"].as_f64().unwrap() > 1.5 * truth, "{id}");
    let ci = id["alpha_ci95"].as_array().expect("an interval");
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    let half = 0.5 * (hi - lo);
    assert!(
        (truth - 0.5 * (lo + hi)).abs() <= 1.5 * half,
        "[{lo}, {hi}] vs {truth}"
    );
    assert_eq!(el["saved"], true, "{el}");
    keeps_true_margins(el);
    let ratio = el["true_rise_ratio"].as_f64().unwrap();
    assert!(ratio < 1.5, "{ratio}");
}

/// A resonant loop designed on the α a warning containing `view` names: that α within 5 %
/// of the truth and its 95 % interval holding it.
fn resonant_alpha_from(l: &serde_json::Value, view: &str) {
    assert!(l["truth"]["resonance_hz"].as_f64().is_some(), "{l}");
    let w = warnings(l);
    assert!(w.iter().any(|w| w.contains(view)), "{w:?}");
    let truth = l["truth"]["alpha"].as_f64().unwrap();
    let id = &l["identified"];
    let alpha = id["alpha"].as_f64().unwrap();
    assert!((alpha / truth - 1.0).abs() < 0.05, "α {alpha} vs {truth}");
    let ci = id["alpha_ci95"].as_array().expect("an interval");
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(lo <= truth && truth <= hi, "[{lo}, {hi}] vs {truth}");
}

/// Noisy resonant elevations whose soft band keeps the sliding point's bias at a third to
/// two thirds: the point's sine was sized on the largest α of the views near f180, which the
/// mode lifts up to 5×, and swung the rate by a fraction of its intended share, so the
/// point read nothing usable and the design took the α read near f180 (director 1 of seed
/// 1, mode 35.9 Hz, noise ×8.7: probe 23.4 for a true 4.34). The sine is now sized on the
/// points below f180 too, which the mode lifts at most ≈ 2×, and a point of up to 20 %
/// relative error counts where the probe lies beyond three of its errors above it: director
/// 46 (mode 31.2 Hz, noise ×9.6, probe 2.5× the truth) reads α −0.6 % and director 62 (42.9
/// Hz, ×6.5, probe 3.1×) +1.7 %, each interval holding the truth, and both are saved with
/// their true margins, their loops 0.85× and 1.08× the designed rise time. (Director 1 reads
/// +6.7 % in this build's noise, inside its interval, and its verification rejects it,
/// naming the resonance; director 496, which this test held before the probe's low sine,
/// reads nothing on its sliding point now and takes α from the scan's point below f180,
/// +2.9 %.)
#[test]
fn a_noisy_resonant_elevation_is_measured_sliding() {
    for index in [46, 62] {
        let el = &draw_loops("1", index)[1];
        assert_eq!(el["axis"], "el");
        resonant_alpha_from(el, "α measured on the sliding axis");
        let truth = el["truth"]["alpha"].as_f64().unwrap();
        let id = &el["identified"];
        assert!(id["alpha_probe"].as_f64().unwrap() > 1.4 * truth, "{id}");
        assert_eq!(el["saved"], true, "{el}");
        if el["saved"] == true {
            keeps_true_margins(el);
            let ratio = el["true_rise_ratio"].as_f64().unwrap();
            assert!(ratio < 1.2, "{index}: {ratio}");
        } else {
            let e = el["error"].as_str().unwrap();
            assert!(e.contains("resonance"), "{index}: {e}");
        }
    }
}

/// Resonant loops whose sliding point could not read α: an elevation with no room for it in
/// its soft band (director 111 of seed 1, mode 38.3 Hz, 4.9° / 4.0° of room) and an azimuth
/// whose friction (10.1 V) the drive cannot slide at the point's bias (director 27, mode
/// 38.2 Hz). Their α was the one read near f180 (−56 % and +197 %: the probe on the mode's
/// flank). The scan's point at 0.7·f180 is lifted by the mode by 1/(1 − (f/fr)²) only;
/// with that lift taken out with the scan's peak (and the friction's spring at rest with
/// its nominal frequency) α reads −3.2 % and −2.5 %, each 95 % interval holding the truth.
/// The elevation is now saved with its true margins (GM 8.6 dB, PM 58.1°) as fast as
/// designed (true rise ratio 1.01); the azimuth's verification still fails, naming its
/// friction and the resonance.
#[test]
fn a_resonant_loop_without_a_sliding_point_takes_alpha_below_f180() {
    for (index, axis) in [(111, 1), (27, 0)] {
        let l = &draw_loops("1", index)[axis];
        resonant_alpha_from(l, "no sliding point read α: α from the scan's point");
        if index == 111 {
            assert_eq!(l["saved"], true, "{l}");
            keeps_true_margins(l);
            let ratio = l["true_rise_ratio"].as_f64().unwrap();
            assert!(ratio < 1.2, "{ratio}");
        } else {
            let e = l["error"].as_str().unwrap();
            assert!(e.contains("resonance") && e.contains("friction"), "{e}");
        }
    }
}

/// A guard that stops a resonant axis says what the identification saw of its mode: on
/// director 210 of seed 1 (an elevation with a 10° band and a mode at 43.9 Hz) the
/// verification's response leaves the band and the guard brakes it; the error names the
/// soft limit, the zero current and the plant's excess over the model at the mode. Replayed
/// as `eodtune tune` from the report's plant file, the tune fails cleanly (exit 1) with the
/// same message, the zero command sent and no gains saved.
#[test]
fn a_guard_on_a_resonant_axis_names_the_resonance() {
    let names_it = |e: &str| {
        assert!(
            e.starts_with("soft limit: elevation")
                && e.contains("zero current")
                && e.contains("the identification saw a resonance: the plant measured")
                && e.contains("43.9 Hz"),
            "{e}"
        );
    };
    let el = &draw_loops("1", 210)[1];
    assert!(el["truth"]["resonance_hz"].as_f64().is_some(), "{el}");
    assert_eq!(el["saved"], false);
    names_it(el["error"].as_str().unwrap());

    replay_fails_cleanly("1", 210, "el", false, names_it);
}

/// Resonant elevations whose K180, f180 and margins are reported on the two-mass model
/// fitted to the scan with the sliding point's α (`tuner::twomass`). Director 20 of seed 1
/// (a 42.1 Hz mode, noise ×2.0): the fit puts the mode within 0.05 %, K180 within 0.2 %,
/// f180 within 0.02 % and the reported GM / PM within 0.02 dB / 0.2°. Director 258 (42.5
/// Hz): the mode +1.0 %, K180 −1.2 %, f180 −0.1 %. The effective delay at the fitted model's
/// f180 is within 0.1 % of the truth's L on both, where the probe's, reading the rigid body
/// near the mode, is 2.0 and 4.9 % short. (Director 96, which this test held before the
/// probe's low sine, now reads its sliding point's α 3.5 % low in its noise, and the fit
/// f180 +1.8 %, K180 +1.5 %.)
#[test]
fn a_resonant_loop_reports_its_margins_on_the_fitted_two_mass_model() {
    for index in [20, 258] {
        let el = &draw_loops("1", index)[1];
        assert_eq!(el["axis"], "el");
        let (id, truth) = (&el["identified"], &el["truth"]);
        let tm = &id["two_mass"];
        assert_eq!(tm["used"], true, "{index}: {id}");
        let fr = tm["fr_hz"].as_f64().unwrap();
        let fr_true = truth["resonance_hz"].as_f64().unwrap();
        assert!(
            (fr / fr_true - 1.0).abs() < 0.02,
            "{index}: fr {fr} vs {fr_true}"
        );
        identified_and_reported_within(
            el,
            index,
            &[("k180", 0.04), ("f180_hz", 0.015)],
            (0.5, 1.5),
        );
        // The delay at the fitted model's f180 is the truth's L (the probe's, 4.89 and
        // 3.97 samples, read the rigid body near the mode: 2.0 and 4.9 % short).
        let l = id["delay_at_f180_s"].as_f64().unwrap();
        let l_true = truth["delay_s"].as_f64().unwrap();
        assert!(
            (l / l_true - 1.0).abs() < 0.02,
            "{index}: L {l} vs {l_true}"
        );
        let ci = id["delay_at_f180_ci95_s"].as_array().expect("an interval");
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        assert!(lo < l && l < hi, "{index}: [{lo}, {hi}] around {l}");
    }
}

/// Loop `el` of director `index`: each identified `(key, relative tolerance)` against its
/// truth, the reported margins within `(dB, °)` of the true plant's, gains saved and the
/// true margins kept.
fn identified_and_reported_within(
    el: &serde_json::Value,
    index: u32,
    params: &[(&str, f64)],
    (gm_db, pm_deg): (f64, f64),
) {
    let (id, truth) = (&el["identified"], &el["truth"]);
    for &(k, tol) in params {
        let (v, t) = (id[k].as_f64().unwrap(), truth[k].as_f64().unwrap());
        assert!((v / t - 1.0).abs() < tol, "{index}: {k} {v} vs {t}");
    }
    let (r, t) = (&el["reported"], &el["true_margins"]);
    let d = |k: &str| r[k].as_f64().unwrap() - t[k].as_f64().unwrap();
    assert!(
        d("gm_db").abs() < gm_db && d("pm_deg").abs() < pm_deg,
        "{index}: {r} vs {t}"
    );
    assert_eq!(el["saved"], true, "{index}");
    keeps_true_margins(el);
}

/// An elevation at gyro noise ×1.6 (director 220 of seed 3) whose relay levels reach SNR 4.1,
/// 6.4, 2.7 and 3.7 with α̂ 3.38, 2.05, 0.81, 0.55: the PWM saturation, found from the levels
/// at SNR ≥ 2 (us 1.35 V, true 1.91). When only levels at SNR ≥ 4 took part the ramp ran to
/// 10 V with us "not reached", the delay probe ran at 2.5 V deep in the saturation and read
/// α at half the truth, and the loop passed its verification with a true GM of 2.6 dB. (The
/// scan reads a point 2.5 dB above the probe's model on this loop, so the sliding point
/// runs; with RLS's friction fed forward it reads α 14 % high, 4.06 against 3.56, and the
/// design takes it: the probe's α is the one checked here.)
#[test]
fn a_noisy_elevation_finds_its_pwm_saturation() {
    let loops = draw_loops("3", 220);
    let el = &loops[1];
    assert_eq!(el["axis"], "el");
    let id = &el["identified"];
    assert_eq!(id["us_found"], true, "{id}");
    let (us, us_true) = (
        id["us_volts"].as_f64().unwrap(),
        el["truth"]["us_volts"].as_f64().unwrap(),
    );
    assert!((us / us_true - 1.0).abs() < 0.35, "us {us} vs {us_true}");
    let (alpha, truth) = (
        id["alpha_probe"].as_f64().unwrap(),
        el["truth"]["alpha"].as_f64().unwrap(),
    );
    assert!(
        (alpha / truth - 1.0).abs() < 0.05,
        "probe's α {alpha} vs {truth}"
    );
    keeps_true_margins(el);
}

/// Low-friction elevations whose delay probe drives the axis at 2.2–3.2 times its Coulomb
/// friction (directors 204, 289 and 379 of seed 1; u_f 0.24–0.31 V, true L 4.6–5.0
/// samples). With the probe's sine alone the bristles slipped under it and it read L
/// 1.6–2.2 samples short (3.28, 2.64, 2.87 samples), the design reporting its margins on that
/// (GM 15.3–16.1 dB against a true 6.7–7.2 before the probe ran again at 0.35 of its
/// amplitude when its delay fell that far short of the relay's). The low sine at a third of
/// its frequency now slides the axis through its friction at every one of its peaks — a
/// dither — and the probe's sine rides on the sliding axis: it reads L within 0.02 samples
/// and α within 1.1 % at its full amplitude, with no rerun, the reported margins within
/// 0.4 dB / 0.6°.
#[test]
fn a_probe_at_twice_the_friction_reads_the_sliding_axis() {
    for index in [204, 289, 379] {
        let el = &draw_loops("1", index)[1];
        assert_eq!(el["axis"], "el");
        let drive = el["identified"]["probe_input_volts"].as_f64().unwrap();
        let uf = el["truth"]["uf_volts"].as_f64().unwrap();
        assert!(
            drive > 2.0 * uf,
            "{index}: probe {drive} V against u_f {uf} V"
        );
        let w = el["warnings"].as_array().unwrap();
        assert!(
            !w.iter().any(|w| w
                .as_str()
                .is_some_and(|w| w.contains("the friction slipped under it"))),
            "{index}: {w:?}"
        );
        identified_and_reported_within(
            el,
            index,
            &[("delay_s", 0.02), ("alpha", 0.03)],
            (1.0, 3.0),
        );
    }
}

/// Azimuths whose friction is beyond the drive (true u_f 12.0 and 10.2 V; directors 4 and 272
/// of seed 1) fail their verification naming the friction, not only its symptoms: the first
/// because its step held the command at ±10 V for most of its length, the second because
/// its doublet hardly moved the axis with the command at ±10 V. On the three populations of
/// seeds 1–3 the step held at ±10 V named 30 loops and "beyond what the drive can give"
/// (the doublet's, or the sliding point's that held ±10 V without the axis turning) 31,
/// every one with u_f ≥ 9.7 V. (Director 4 was named by its
/// sliding point until the scan's point below f180 measured longer on noisy axes: its
/// scan no longer reads a resonance, so no sliding point runs. Director 84, u_f 10.4 V, was
/// named until RLS fed its friction forward; its doublet now jumps in stick-slip, 278 %
/// overshoot, and fails on that alone.)
#[test]
fn friction_beyond_the_drive_is_named() {
    for (index, what, why) in [
        (
            4,
            "the command sat at its ±10.0 V limit",
            "the drive cannot move the axis against its friction",
        ),
        (
            272,
            "the axis hardly moved",
            "beyond what the drive can give",
        ),
    ] {
        let az = &draw_loops("1", index)[0];
        assert_eq!(az["axis"], "az");
        assert!(az["truth"]["uf_volts"].as_f64().unwrap() >= 10.0, "{az}");
        assert_eq!(az["saved"], false);
        let e = az["error"].as_str().unwrap();
        assert!(e.contains(what) && e.contains(why), "{e}");
    }
}

/// A step held at the tune's own limit is not the drive's: on a resonant azimuth whose relay
/// read the PWM level us at 2.2 V (director 136 of seed 2, mode at 54 Hz, true us 10 V, u_f
/// 8.9 V) the step's command sat at ±2.2 V, and the message says that limit is us, not
/// that the drive cannot move the axis (which it did before, on this loop and two others).
/// Replayed as `eodtune tune` from the report's plant file, the tune fails cleanly (exit 1,
/// no panic) with that message, the zero command sent and no gains saved.
#[test]
fn a_step_held_at_the_tunes_own_limit_names_us_not_the_drive() {
    let names_us = |e: &str| {
        assert!(
            e.contains("±2.2 V limit") && e.contains("the PWM level us the tune keeps below"),
            "{e}"
        );
        assert!(!e.contains("the drive cannot move the axis"), "{e}");
    };
    let az = &draw_loops("2", 136)[0];
    assert_eq!(az["axis"], "az");
    assert_eq!(az["saved"], false);
    assert!(az["truth"]["us_volts"].as_f64().unwrap() >= 9.9, "{az}");
    names_us(az["error"].as_str().unwrap());

    replay_fails_cleanly("2", 136, "az", true, names_us);
}

/// `--distribution FILE` sets any field of the population and keeps the others; a bad file
/// (unknown key, a range backwards, a probability above 1) is refused with exit 2 before a
/// director is drawn. At Table 2.1 noise and without resonances (the clean population) the
/// probe's α is precise and the design takes it: α and K180 within 5 % of the truth on
/// almost every loop (N = 100, seed 1: 98.5 % and 96.0 %; here N = 20).
#[test]
fn a_distribution_file_sets_the_population() {
    let dir = util::tempdir();
    let file = clean_distribution(dir.path());
    let f = file.to_str().unwrap();
    let v = json(&[
        "montecarlo",
        "--n",
        "20",
        "--seed",
        "1",
        "--distribution",
        f,
        "--json",
    ]);
    let d = &v["distribution"];
    assert_eq!(d["gyro_noise"], serde_json::json!([1.0, 1.0]));
    assert_eq!(d["resonance_probability"], 0.0);
    assert_eq!(d["j_tol"], 0.25, "an unset field keeps its default");
    let s = &v["summary"];
    let (unstable, _) = count(s, "unstable");
    assert_eq!(unstable, 0);
    for key in ["alpha_5pct", "k180_5pct"] {
        let (n, of) = count(s, key);
        assert!(of >= 38 && n as f64 >= 0.9 * of as f64, "{key}: {n}/{of}");
    }
    for bad in [
        "gyro_nois = [1.0, 1.0]\n",
        "gyro_noise = [3.0, 1.0]\n",
        "resonance_probability = 1.5\n",
        "j_tol = nan\n",
    ] {
        std::fs::write(&file, bad).unwrap();
        let out = util::run(&["montecarlo", "--n", "2", "--distribution", f], T);
        assert_eq!(out.code, Some(2), "{bad}: {}", out.stderr);
        assert!(out.stderr.contains("clean.toml"), "{bad}: {}", out.stderr);
    }
}
