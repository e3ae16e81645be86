//! `eodtune montecarlo`: tune a population of emulated directors and judge every chosen
//! controller on its director's true model (see `crate::montecarlo`).

use std::time::Instant;

use anyhow::{Context, Result};

use crate::cli::{MontecarloArgs, MontecarloCommand, MontecarloOutput};
use crate::commands::tune::{TunerFile, rule_of};
use crate::montecarlo::{self as mc, Distribution, Results};
use crate::provenance::Provenance;

pub fn run(args: &MontecarloArgs) -> Result<()> {
    if let Some(MontecarloCommand::Merge { files, output }) = &args.command {
        let mut parts = Vec::with_capacity(files.len());
        for f in files {
            let text = match std::fs::read_to_string(f) {
                Ok(t) => t,
                Err(e) => crate::bad_input!("reading {}: {e}", f.display()),
            };
            let r: Results = match serde_json::from_str(&text) {
                Ok(r) => r,
                Err(e) => crate::bad_input!("{} is not a montecarlo result file: {e}", f.display()),
            };
            if r.provenance.seed.is_none() {
                crate::bad_input!(
                    "{} is not a montecarlo result file: it names no population seed",
                    f.display()
                );
            }
            parts.push((f.display().to_string(), r));
        }
        let all = match mc::merge(parts) {
            Ok(a) => a,
            Err(e) => crate::bad_input!("{e}"),
        };
        return emit(&all, output, None);
    }
    let o = &args.output;
    if let Some(path) = &o.out {
        crate::output::check_file(path, "--out")?;
    }
    if let Some(dir) = &o.report {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating report directory {}", dir.display()))?;
    }
    let dist = match &args.distribution {
        None => Distribution::default(),
        Some(path) => {
            let text = match std::fs::read_to_string(path) {
                Ok(t) => t,
                Err(e) => crate::bad_input!("reading {}: {e}", path.display()),
            };
            match Distribution::from_toml_str(&text) {
                Ok(d) => d,
                Err(e) => crate::bad_input!("{}: {e}", path.display()),
            }
        }
    };
    let rule = rule_of(args.rule);
    let indices: Vec<u64> = (0..args.n)
        .filter(|i| args.shard.is_none_or(|s| i % s.m == s.k))
        .collect();
    let started = Instant::now();
    let draws = mc::run(&dist, args.seed, &indices, rule, args.jobs)?;
    // The population's tuner configuration is the default one (every director is tuned the
    // way `eodtune tune` is without --config); the plants are the distribution's.
    let provenance = Provenance::new("montecarlo")
        .with_iface("sim", args.seed)
        .with_tuner_config(&TunerFile::default());
    let results = Results {
        provenance,
        n: args.n,
        rule: rule.name().to_string(),
        distribution: dist,
        draws,
    };
    emit(&results, o, Some(started.elapsed().as_secs_f64()))
}

fn emit(r: &Results, o: &MontecarloOutput, wall_s: Option<f64>) -> Result<()> {
    let s = mc::summarize(&r.draws);
    let worst = mc::worst(&r.draws, 10);
    if let Some(path) = &o.out {
        crate::output::write_atomic(path, serde_json::to_string(r)?.as_bytes())?;
    }
    if let Some(dir) = &o.report {
        crate::output::write_atomic(
            &dir.join(crate::report::OUTCOME_FILE),
            serde_json::to_string(r)?.as_bytes(),
        )?;
        crate::report::montecarlo::render(r, dir)?;
    }
    if o.json {
        let v = r.provenance.stamp(serde_json::json!({
            "n": r.n,
            "draws": r.draws.len(),
            "rule": r.rule,
            "distribution": r.distribution,
            "summary": s,
            "worst": worst.iter().map(|(i, a, why, _)| serde_json::json!({
                "index": i, "axis": a, "why": why})).collect::<Vec<_>>(),
            "wall_time_s": wall_s,
        }));
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!(
            "{}",
            crate::report::montecarlo::summary_text(r, &s, &worst, wall_s)
        );
    }
    Ok(())
}
