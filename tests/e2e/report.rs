//! `eodtune report`: the report layer renders from a result document alone. A live run's
//! report and the one redrawn from its `outcome.json` are byte-identical; the Markdown of
//! saved documents is held by golden files (`tests/fixtures/report/*/expected.md`; set
//! `EODTUNE_UPDATE_GOLDEN=1` to rewrite them after a deliberate change); files that are not
//! result documents are refused as usage errors.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::util::{repo, run, tempdir};

const T: Duration = Duration::from_secs(300);

fn fixture(kind: &str) -> PathBuf {
    repo().join("tests/fixtures/report").join(kind)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Every file of `a` but `outcome.json` is in `b` with the same bytes, and `b` has no other.
fn assert_same_dir(a: &Path, b: &Path) {
    let names = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .expect("read dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .filter(|n| n != "outcome.json")
            .collect();
        v.sort();
        v
    };
    let (na, nb) = (names(a), names(b));
    assert_eq!(na, nb, "files of {} and {}", a.display(), b.display());
    assert!(!na.is_empty());
    for n in na {
        let (x, y) = (
            std::fs::read(a.join(&n)).expect("read"),
            std::fs::read(b.join(&n)).expect("read"),
        );
        assert!(
            x == y,
            "{n} differs between the live and the redrawn report"
        );
    }
}

/// Run `args` with `--report DIR/live`, redraw `DIR/live/outcome.json` into `DIR/again`,
/// and compare the two directories.
fn live_and_redrawn(args: &[&str], main_md: &str) {
    let dir = tempdir();
    let live = dir.path().join("live");
    let again = dir.path().join("again");
    let mut all = args.to_vec();
    all.extend(["--report", s(&live)]);
    let o = run(&all, T);
    assert_eq!(o.code, Some(0), "{args:?}: {}", o.stderr);
    assert!(live.join("outcome.json").is_file(), "no outcome.json");
    let o = run(
        &["report", s(&live.join("outcome.json")), "--out", s(&again)],
        T,
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    // The result on stdout names the Markdown written.
    assert!(
        o.stdout
            .contains(&format!("{}", again.join(main_md).display())),
        "{}",
        o.stdout
    );
    assert_same_dir(&live, &again);
}

#[test]
fn a_tune_report_redrawn_from_its_outcome_is_identical() {
    live_and_redrawn(&["tune", "--axis", "az", "--seed", "3"], "report.md");
}

#[test]
fn fra_analyze_and_montecarlo_reports_redrawn_from_their_outcomes_are_identical() {
    let dir = tempdir();
    let gains = dir.path().join("gains.toml");
    let log = dir.path().join("tune.log");
    let o = run(
        &[
            "tune",
            "--axis",
            "az",
            "--gains-out",
            s(&gains),
            "--log-frames",
            s(&log),
        ],
        T,
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    live_and_redrawn(
        &[
            "fra",
            "--axis",
            "az",
            "--gains",
            s(&gains),
            "--f-min",
            "5",
            "--f-max",
            "60",
            "--points",
            "8",
        ],
        "fra.md",
    );
    live_and_redrawn(&["analyze", s(&log)], "analyze.md");
    live_and_redrawn(&["montecarlo", "--n", "2", "--seed", "4"], "montecarlo.md");
    // `analyze --json` prints the same document: it redraws the same Markdown.
    let o = run(&["analyze", s(&log), "--json"], T);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let doc = dir.path().join("analysis.json");
    std::fs::write(&doc, &o.stdout).expect("write");
    let out = dir.path().join("from-json");
    let o = run(&["report", s(&doc), "--out", s(&out)], T);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(
        std::fs::read_to_string(out.join("analyze.md"))
            .expect("analyze.md")
            .contains("## Tick continuity")
    );
}

/// The Markdown of each saved document against its golden file.
#[test]
fn saved_documents_render_their_golden_markdown() {
    for (kind, md) in [
        ("tune", "report.md"),
        ("analyze", "analyze.md"),
        ("montecarlo", "montecarlo.md"),
    ] {
        let dir = tempdir();
        let o = run(
            &[
                "report",
                s(&fixture(kind).join("outcome.json")),
                "--out",
                s(dir.path()),
            ],
            T,
        );
        assert_eq!(o.code, Some(0), "{kind}: {}", o.stderr);
        let got = std::fs::read_to_string(dir.path().join(md)).expect("markdown");
        let golden = fixture(kind).join("expected.md");
        if std::env::var_os("EODTUNE_UPDATE_GOLDEN").is_some() {
            std::fs::write(&golden, &got).expect("write golden");
            continue;
        }
        let want = std::fs::read_to_string(&golden).expect("golden file");
        if got != want {
            let line = got
                .lines()
                .zip(want.lines())
                .position(|(a, b)| a != b)
                .unwrap_or_else(|| got.lines().count().min(want.lines().count()));
            panic!(
                "{kind}: {md} differs from {} from line {}:\n got: {:?}\nwant: {:?}\n\
                 (EODTUNE_UPDATE_GOLDEN=1 rewrites the golden files after a deliberate change)",
                golden.display(),
                line + 1,
                got.lines().nth(line),
                want.lines().nth(line)
            );
        }
    }
}

#[test]
fn the_golden_tune_report_shows_the_failed_axis_and_the_plots() {
    let dir = tempdir();
    let o = run(
        &[
            "report",
            s(&fixture("tune").join("outcome.json")),
            "--out",
            s(dir.path()),
        ],
        T,
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let md = std::fs::read_to_string(dir.path().join("report.md")).expect("report.md");
    assert!(md.contains("## Failed axes"), "{md}");
    assert!(md.contains("- **el**: el: sensor fault"), "{md}");
    for plot in ["az_relay.svg", "az_rls.svg", "az_bode.svg", "az_verify.svg"] {
        assert!(md.contains(&format!("]({plot})")), "{plot} not linked");
        let svg = std::fs::read_to_string(dir.path().join(plot)).expect("svg");
        assert!(
            svg.starts_with("<svg") && svg.contains("<polyline"),
            "{plot}"
        );
    }
    // No plot for the axis that has no outcome.
    assert!(!dir.path().join("el_relay.svg").exists());
}

#[test]
fn files_that_are_not_result_documents_are_refused_as_usage_errors() {
    let dir = tempdir();
    let out = dir.path().join("out");
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write");
        p
    };
    let summary = write(
        "tune.json",
        r#"{"command":"tune","schema_version":3,"axes":{}}"#,
    );
    let check = write("check.json", r#"{"command":"check","verdict":"GO"}"#);
    let garbage = write("garbage.json", "not json at all");
    let anon = write("anon.json", r#"{"n":3}"#);
    let broken = write(
        "broken.json",
        r#"{"command":"fra","schema_version":3,"interface":"sim"}"#,
    );
    let missing = dir.path().join("missing.json");
    for (file, needle) in [
        (&summary, "carries no traces"),
        (&check, "`eodtune check` results have no report"),
        (&garbage, "is not JSON"),
        (&anon, "names no eodtune command"),
        (&broken, "is not a `fra` result document"),
        (&missing, "No such file"),
    ] {
        let o = run(&["report", s(file), "--out", s(&out)], T);
        assert_eq!(o.code, Some(2), "{}: {}", file.display(), o.stderr);
        assert!(
            o.stderr.contains(needle),
            "{}: {}",
            file.display(),
            o.stderr
        );
        assert!(!out.exists(), "nothing is written for a refused document");
    }
    // --out naming a file is refused too.
    let o = run(
        &[
            "report",
            s(&fixture("tune").join("outcome.json")),
            "--out",
            s(&garbage),
        ],
        T,
    );
    assert_eq!(o.code, Some(2), "{}", o.stderr);
}

/// A saved document edited by hand or damaged: gaps (null), absurd numbers and traces cut
/// short render without a panic (plots skip or draw what is finite); a field of the wrong type
/// is refused as a usage error.
#[test]
fn damaged_documents_render_or_are_refused_never_panic() {
    let text = std::fs::read_to_string(fixture("tune").join("outcome.json")).expect("fixture");
    let base: serde_json::Value = serde_json::from_str(&text).expect("json");
    // Every float of the numbers and traces replaced in turn by each of these.
    fn damage(v: &mut serde_json::Value, with: &serde_json::Value, n: &mut usize) {
        match v {
            serde_json::Value::Number(x) if x.is_f64() => {
                *n += 1;
                if (*n).is_multiple_of(5) {
                    *v = with.clone();
                }
            }
            serde_json::Value::Array(a) => {
                if a.len() > 10 && a.iter().all(|x| x.is_number() || x.is_null()) {
                    a.truncate(a.len() / 3);
                }
                a.iter_mut().for_each(|x| damage(x, with, n));
            }
            serde_json::Value::Object(m) => m.values_mut().for_each(|x| damage(x, with, n)),
            _ => {}
        }
    }
    let dir = tempdir();
    for (i, with) in [
        serde_json::Value::Null,
        serde_json::json!(1e300),
        serde_json::json!(-1e300),
        serde_json::json!(0.0),
    ]
    .iter()
    .enumerate()
    {
        let mut doc = base.clone();
        damage(&mut doc["axes"], with, &mut 0);
        let file = dir.path().join(format!("damaged-{i}.json"));
        std::fs::write(&file, doc.to_string()).expect("write");
        let out = dir.path().join(format!("out-{i}"));
        let o = run(&["report", s(&file), "--out", s(&out)], T);
        assert_eq!(o.code, Some(0), "{with}: {}", o.stderr);
        assert!(out.join("report.md").is_file(), "{with}");
    }
    let mut doc = base;
    doc["axes"][0]["outcome"]["plant_time_s"] = serde_json::json!("ten seconds");
    let file = dir.path().join("wrong-type.json");
    std::fs::write(&file, doc.to_string()).expect("write");
    let o = run(&["report", s(&file), "--out", s(&dir.path().join("x"))], T);
    assert_eq!(o.code, Some(2), "{}", o.stderr);
    assert!(
        o.stderr.contains("is not a `tune` result document"),
        "{}",
        o.stderr
    );
}
