//! `eodtune analyze LOG`: field diagnostics on a candump log, offline (docs/GUIDE.md §8,
//! *Analysing a log*).

use anyhow::Result;
use tuner::commutation::Commutation;

use crate::analyze::{self, identify::Setup, render};
use crate::cli::{AnalyzeArgs, RuleArg, TuneArgs};
use crate::commands::tune::{TunerFile, axes_of, driver_config, tune_config};
use crate::output;

pub fn run(args: &AnalyzeArgs) -> Result<()> {
    let file = TunerFile::load(args.config.as_deref())?;
    if !args.log_file.is_file() {
        crate::bad_input!("the log {} is not a readable file", args.log_file.display());
    }
    if let Some(p) = &args.csv {
        output::check_file(p, "--csv")?;
    }
    if let Some(d) = &args.report {
        output::check_dir(d, "--report")?;
    }
    // The configuration the live commands used: `tune`'s defaults (margin rule, 45°) with the
    // tuner file; the single experiments run with the default file.
    let tune_args = TuneArgs {
        iface: crate::cli::IfaceArgs {
            iface: "sim".into(),
            plant: None,
            seed: 1,
            arm: false,
            log_frames: None,
            rt: crate::cli::RtArgs {
                realtime: None,
                rt_priority: crate::rt::DEFAULT_PRIORITY,
                cpu: None,
            },
            timing_json: None,
        },
        axis: args.axis,
        rule: args.rule.unwrap_or(RuleArg::Margin),
        pm: args.pm,
        json: true,
        report: None,
        gains_out: None,
        config: None,
        print_config: false,
        fra: false,
    };
    let setup = Setup {
        tune: tune_config(&tune_args, &file)?,
        tune_driver: driver_config(true, &file)?,
        experiment_driver: driver_config(true, &TunerFile::default())?,
    };
    let commutation = Commutation {
        pole_pairs: file.commutation.pole_pairs,
        offset_rad: file.commutation.offset_rad,
    };
    let a = analyze::analyse(&args.log_file, &axes_of(args.axis), &setup, &commutation)?;
    let log_path = args.log_file.display().to_string();
    let iface = a.log.ifaces.first().cloned();
    let mut prov = crate::provenance::Provenance::new("analyze").with_tuner_config(&file);
    prov.iface = iface;
    let mut write_errors = Vec::new();
    if let Some(p) = &args.csv
        && let Err(e) = output::write_atomic(p, render::csv(&a).as_bytes())
    {
        write_errors.push(format!("csv: {}", crate::chain_text(&e)));
    }
    // The report and the summary are rendered from the same document `--json` prints.
    let mut v = prov.stamp(render::json(&a, &log_path));
    let doc: crate::report::analyze::AnalyzeDoc = serde_json::from_value(v.clone())?;
    if let Some(d) = &args.report {
        match crate::report::write_and_render(&v, d) {
            Ok(path) if !args.json => eprintln!("report: {}", path.display()),
            Ok(_) => {}
            Err(e) => write_errors.push(format!("report: {}", crate::chain_text(&e))),
        }
    }
    if args.json {
        if let serde_json::Value::Object(m) = &mut v {
            m.insert("write_errors".into(), serde_json::json!(write_errors));
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", crate::report::analyze::summary(&doc));
    }
    if !write_errors.is_empty() {
        anyhow::bail!("analyze: {}", write_errors.join("; "));
    }
    Ok(())
}
