//! `eodtune fra` and `tune --fra` on the in-process emulator (docs/MODEL.md §7.6–§7.7):
//! the JSON result with its provenance header, the per-point plant and open loop, the
//! comparison with the identified model, the report, and the refusals.

use std::time::Duration;

use crate::util::{json, run, tempdir};

const LONG: Duration = Duration::from_secs(600);

/// Tune (gains and identified model), then sweep azimuth with those gains and model: every
/// point within 1 dB / 5° of the identified model below 60 Hz where usable, no resonance on
/// the default plant, the Markdown report with its Bode plot, the provenance header.
#[test]
fn fra_after_tune_compares_with_the_identified_model() {
    let dir = tempdir();
    let gains = dir.path().join("gains.toml");
    let gains_s = gains.to_str().expect("utf-8");
    let t = run(&["tune", "--json", "--gains-out", gains_s], LONG);
    assert_eq!(t.code, Some(0), "{}", t.stderr);
    let tv = json(&t.stdout);
    let id = &tv["axes"]["az"]["identified"];
    let (alpha, delay_ms) = (
        id["alpha"].as_f64().expect("alpha"),
        id["delay_s"].as_f64().expect("delay") * 1e3,
    );
    let report = dir.path().join("rep");
    let out = run(
        &[
            "fra",
            "--axis",
            "az",
            "--gains",
            gains_s,
            "--alpha",
            &alpha.to_string(),
            "--delay-ms",
            &delay_ms.to_string(),
            "--json",
            "--report",
            report.to_str().expect("utf-8"),
        ],
        LONG,
    );
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let v = json(&out.stdout);
    assert_eq!(v["command"], "fra");
    assert_eq!(v["iface"], "sim");
    assert!(v["schema_version"].as_u64().is_some() && v["plant"].is_object());
    let a = &v["analysis"];
    assert_eq!(a["model_source"], "identified");
    let pts = a["points"].as_array().expect("points");
    assert!(pts.len() >= 40, "{} points", pts.len());
    let f0 = pts[0]["freq_hz"].as_f64().expect("f");
    let f1 = pts[pts.len() - 1]["freq_hz"].as_f64().expect("f");
    assert!(f0 <= 5.01 && f1 >= 99.9, "{f0}..{f1}");
    let mut n = 0;
    for p in pts.iter().filter(|p| p["usable"] == true) {
        let f = p["freq_hz"].as_f64().expect("f");
        let d_db = p["plant_db"].as_f64().expect("db") - p["model_db"].as_f64().expect("db");
        let d_deg = p["plant_deg"].as_f64().expect("deg") - p["model_deg"].as_f64().expect("deg");
        // The identified model has no electrical pole and no hold factor (+0.55 dB at
        // 100 Hz): compare up to 60 Hz.
        if f <= 60.0 {
            assert!(
                d_db.abs() < 1.0 && d_deg.abs() < 5.0,
                "{f} Hz: {d_db} dB {d_deg}°"
            );
            n += 1;
        }
        // Open loop = controller × plant.
        assert!(p["loop_db"].as_f64().expect("loop").is_finite());
    }
    assert!(n >= 25, "{n} usable points below 60 Hz");
    assert_eq!(a["notches"].as_array().map(Vec::len), Some(0), "{a}");
    let gm = a["margins"]["measured"]["gm_db"]
        .as_f64()
        .expect("measured gm");
    let gm_model = a["margins"]["model_gm_db"].as_f64().expect("model gm");
    assert!((gm - gm_model).abs() < 1.5, "{gm} vs {gm_model}");
    let md = std::fs::read_to_string(report.join("fra.md")).expect("fra.md");
    assert!(
        md.contains("az_fra_bode.svg") && md.contains("Resonances: none"),
        "{md}"
    );
    let svg = std::fs::read_to_string(report.join("az_fra_bode.svg")).expect("svg");
    assert!(svg.contains("<svg") && svg.contains("plant G, measured"));
}

/// A two-mass resonance at 50 Hz, 10 % damped, in elevation: `tune --fra` sweeps with the
/// tuned gains, finds it and suggests a notch, in the JSON and in the report. The tune's
/// identified model is itself biased by the resonance (the pre-flight detunes the loop for
/// it), which moves the residual's peak by a few per cent (52.0 Hz here); hence 8 %. At the
/// emulator's default 45 Hz the peak's falling flank lies at 47–49 Hz, on the gyro's 49 Hz
/// tone, where the sweep's points lose coherence: the detection finds no peak at 10 %
/// damping and reads 48.9 Hz at 12 % (the 5 % criterion against the true model, without the
/// tone's coincidence, is `tuner/tests/fra.rs`).
#[test]
fn tune_fra_finds_a_resonance_and_suggests_a_notch() {
    let dir = tempdir();
    let plant = crate::util::write(
        dir.path(),
        "plant.toml",
        "[el.resonance]\nenabled = true\nfreq_hz = 50.0\ndamping_ratio = 0.1\n",
    );
    let report = dir.path().join("rep");
    let out = run(
        &[
            "tune",
            "--axis",
            "el",
            "--plant",
            plant.to_str().expect("utf-8"),
            "--fra",
            "--json",
            "--report",
            report.to_str().expect("utf-8"),
        ],
        LONG,
    );
    let v = json(&out.stdout);
    let fra = v["fra"].as_array().expect("fra array");
    if fra.is_empty() {
        // The tune itself refused this plant (its pre-flight check): nothing to sweep.
        assert_ne!(out.code, Some(0), "{}", out.stderr);
        return;
    }
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    let notches = fra[0]["analysis"]["notches"].as_array().expect("notches");
    assert_eq!(notches.len(), 1, "{}", fra[0]["analysis"]["detection"]);
    let f = notches[0]["resonance"]["freq_hz"].as_f64().expect("f");
    assert!((f / 50.0 - 1.0).abs() < 0.08, "{f}");
    let n = &notches[0]["notch"];
    assert!(n["depth_db"].as_f64().expect("depth") < -3.0);
    assert_eq!(n["fs_hz"].as_f64(), Some(512.0));
    let md = std::fs::read_to_string(report.join("report.md")).expect("report.md");
    assert!(
        md.contains("Suggested notch") && md.contains("el_fra_bode.svg"),
        "{md}"
    );
}

#[test]
fn fra_refuses_bad_input_before_anything_moves() {
    run(&["fra", "--axis", "az"], LONG).assert_bad_input("--gains");
    let dir = tempdir();
    let g = crate::util::write(dir.path(), "g.toml", "[az]\nk = 10.0\nti_s = 0.05\n");
    let g = g.to_str().expect("utf-8");
    run(
        &[
            "fra", "--axis", "az", "--gains", g, "--f-min", "50", "--f-max", "20",
        ],
        LONG,
    )
    .assert_bad_input("f_min");
    run(&["fra", "--axis", "az", "--gains", g, "--bias", "2"], LONG).assert_bad_input("bias");
    run(
        &[
            "fra",
            "--axis",
            "az",
            "--gains",
            g,
            "--alpha=-1",
            "--delay-ms",
            "5",
        ],
        LONG,
    )
    .assert_bad_input("alpha");
}
