//! The tuner's configuration pieces that are read from files, on arbitrary text.
//!
//! The first byte picks the document:
//! * even: a tuner file in the shape `eodtune tune --config` reads (`[soft_limits]` and
//!   `[verify]` are the tuner's own serde types `tuner::driver::SoftLimits` and
//!   `tuner::procedure::VerifyCriteria`; `[relay]`, `[excitation]`, `[pid]`, `[pid_config]`
//!   feed the constructors `RelayExperiment::new`, `Excitation::new`, `Pid::new` and
//!   `AxisTuning::new`);
//! * odd: a controller file (with or without its `[provenance]` table) through the binary's
//!   own loader `GainsFile::load` (`src/gains.rs`, compiled into this target unchanged).
//!
//! Invariants:
//! * never panics;
//! * `SoftLimits::band(start)`, when it accepts, returns a finite band around the start angle,
//!   no wider than ±`half_width_deg` and inside the end stops less the margin;
//! * an accepted controller builds a `Pid` whose output stays finite and within ±u_max;
//! * an accepted `AxisTuning` runs 64 ticks of samples without panicking, commands finite
//!   and within ±10 V;
//! * an accepted excitation gives finite samples.
#![no_main]

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::OnceLock;

use hal::AxisSample;
use libfuzzer_sys::fuzz_target;
use serde::Deserialize;
use tuner::driver::SoftLimits;
use tuner::excitation::{Excitation, ExcitationConfig};
use tuner::experiment::{Control, Experiment};
use tuner::pid::{Pid, PidConfig, PidGains};
use tuner::procedure::{AxisTuning, TuneConfig, VerifyCriteria};
use tuner::relay::{RelayConfig, RelayExperiment};

#[allow(dead_code, clippy::all)]
#[path = "../../src/gains.rs"]
mod gains;

// What `src/gains.rs` uses from the binary's crate root: the bad-input marker and the atomic
// writer (the loader under test never writes).
#[derive(Debug)]
pub struct BadInput(pub String);

impl BadInput {
    pub fn msg(text: impl Into<String>) -> anyhow::Error {
        anyhow::Error::new(BadInput(text.into()))
    }
}

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

#[allow(dead_code)]
mod output {
    pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
        Ok(std::fs::write(path, bytes)?)
    }
}

#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct RelayDoc {
    d_start_volts: f64,
    d_factor: f64,
    d_max_volts: f64,
    min_snr: f64,
    tol: f64,
    min_periods: u32,
    max_periods: u32,
}

impl Default for RelayDoc {
    fn default() -> Self {
        let r = TuneConfig::default().relay;
        RelayDoc {
            d_start_volts: r.d_start_volts,
            d_factor: r.d_factor,
            d_max_volts: r.d_max_volts,
            min_snr: r.min_snr,
            tol: r.tol,
            min_periods: r.min_periods,
            max_periods: r.max_periods,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ExcitationDoc {
    rms_rad_s: f64,
    seed: u64,
}

impl Default for ExcitationDoc {
    fn default() -> Self {
        let e = TuneConfig::default().excitation;
        ExcitationDoc {
            rms_rad_s: e.rms_rad_s,
            seed: e.seed,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct TunerDoc {
    soft_limits: SoftLimits,
    verify: VerifyCriteria,
    relay: RelayDoc,
    excitation: ExcitationDoc,
    pid: Option<PidGains>,
    pid_config: Option<PidConfig>,
    /// Start angle for the soft-limit band, degrees.
    start_deg: Option<f64>,
}

fn check_band(lim: &SoftLimits, start_rad: f64) {
    let Ok((lo, hi)) = lim.band(start_rad) else {
        return;
    };
    let lo_stop = (lim.end_stop_low_deg + lim.end_stop_margin_deg).to_radians();
    let hi_stop = (lim.end_stop_high_deg - lim.end_stop_margin_deg).to_radians();
    let hw = lim.half_width_deg.to_radians();
    let eps = 1e-12 * (1.0 + start_rad.abs());
    assert!(
        lo.is_finite() && hi.is_finite(),
        "{lim:?} at {start_rad}: [{lo}, {hi}]"
    );
    assert!(
        lo <= start_rad && start_rad <= hi,
        "{lim:?} at {start_rad}: [{lo}, {hi}]"
    );
    assert!(
        lo >= lo_stop - eps && hi <= hi_stop + eps,
        "{lim:?}: [{lo}, {hi}]"
    );
    assert!(
        start_rad - lo <= hw + eps && hi - start_rad <= hw + eps,
        "{lim:?} at {start_rad}: [{lo}, {hi}] wider than ±{hw} rad"
    );
}

fn check_pid(gains: PidGains, cfg: PidConfig) {
    let Ok(mut pid) = Pid::new(gains, cfg) else {
        return;
    };
    for n in 0..16 {
        let y = if n % 2 == 0 { 0.3 } else { -0.3 };
        let u = pid.update(0.1, y);
        assert!(
            u.is_finite() && u.abs() <= cfg.u_max_volts,
            "{gains:?} {cfg:?}: u = {u}"
        );
    }
}

fn tuner_doc(text: &str) {
    let Ok(doc) = toml::from_str::<TunerDoc>(text) else {
        return;
    };
    let lim = doc.soft_limits;
    for start_deg in [0.0, 10.0, -20.0, 70.0, doc.start_deg.unwrap_or(1.0)] {
        check_band(&lim, f64::to_radians(start_deg));
    }
    if let Some(g) = doc.pid {
        check_pid(g, doc.pid_config.unwrap_or_default());
    }
    let relay = RelayConfig {
        d_start_volts: doc.relay.d_start_volts,
        d_factor: doc.relay.d_factor,
        d_max_volts: doc.relay.d_max_volts,
        min_snr: doc.relay.min_snr,
        tol: doc.relay.tol,
        min_periods: doc.relay.min_periods,
        max_periods: doc.relay.max_periods,
        ..TuneConfig::default().relay
    };
    let _ = RelayExperiment::new(relay);
    let excitation = ExcitationConfig {
        rms_rad_s: doc.excitation.rms_rad_s,
        seed: doc.excitation.seed,
    };
    if let Ok(mut e) = Excitation::new(excitation) {
        for _ in 0..16 {
            let r = e.next_rad_s();
            assert!(r.is_finite(), "{excitation:?}: {r}");
        }
    }
    let cfg = TuneConfig {
        relay,
        excitation,
        soft_limits: Some(lim),
        verify: doc.verify,
        ..TuneConfig::default()
    };
    if let Ok(mut t) = AxisTuning::new(cfg) {
        let start = doc
            .start_deg
            .unwrap_or(1.0)
            .to_radians()
            .rem_euclid(std::f64::consts::TAU);
        for tick in 0..64u16 {
            let s = AxisSample {
                gyro_fine_rad_s: 1e-3 * f64::from(tick % 7),
                gyro_coarse_rad_s: 1e-3 * f64::from(tick % 7),
                resolver_rad: start,
            };
            match t.handle_sample(tick, &s) {
                Ok(Control::Command { u_volts }) => {
                    assert!(u_volts.is_finite() && u_volts.abs() <= 10.0, "{u_volts}")
                }
                Ok(Control::Done) | Err(_) => break,
            }
        }
    }
}

fn gains_path() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        // tmpfs where there is one: the loader reads a path, and a disk file per run is slow.
        let shm = std::path::Path::new("/dev/shm");
        let dir = if shm.is_dir() {
            shm.to_path_buf()
        } else {
            std::env::temp_dir()
        };
        dir.join(format!("eodtune-fuzz-gains-{}.toml", std::process::id()))
    })
}

fn gains_file(data: &[u8]) {
    let path = gains_path();
    let Ok(mut f) = std::fs::File::create(path) else {
        return;
    };
    if f.write_all(data).is_err() {
        return;
    }
    drop(f);
    let Ok(file) = gains::GainsFile::load(path) else {
        return;
    };
    for a in [file.az, file.el].into_iter().flatten() {
        a.pid().validate().expect("the loader validated the gains");
        let cfg = a.pid_config(true);
        Pid::new(a.pid(), cfg).expect("accepted by the loader, refused by Pid::new");
        check_pid(a.pid(), cfg);
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    if which % 2 == 1 {
        gains_file(rest);
    } else if let Ok(text) = std::str::from_utf8(rest) {
        tuner_doc(text);
    }
});
