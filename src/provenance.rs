//! Provenance: where a result came from.
//!
//! Every JSON result (`tune`, `identify`, `fra`, `analyze`, `check`, `montecarlo`), every
//! report and every gains file carries the same header, so a file found on a bench laptop a
//! year later still says which build made it, when, against which interface, with which seed,
//! tuner configuration and (for the built-in emulator) plant file.
//!
//! The header is flat: its keys sit at the top level of the JSON object (see
//! [`Provenance::insert_into`]), beside the command's own results.

use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

/// Version of the layout of eodtune's JSON results. Raised when a key changes meaning or goes
/// (3: design gains are `k`/`ti_s`/`td_s` everywhere, as in the gains object).
pub const SCHEMA_VERSION: u32 = 3;

/// `<crate version> (git <describe>)` when built from a checkout (see build.rs).
pub const EODTUNE_VERSION: &str = env!("EODTUNE_VERSION");

/// The header every result carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub schema_version: u32,
    pub eodtune_version: String,
    /// The subcommand that made the result (`tune`, `fra`, ...).
    pub command: String,
    /// When the result was made, UTC, RFC 3339 to the second (`2026-12-17T10:04:05Z`).
    pub created_utc: String,
    /// The interface (`sim`, `can:vcan0`, `slcan:/dev/ttyACM0`), or None for offline commands.
    pub iface: Option<String>,
    /// The emulator's noise seed (only with `--iface sim`; a seed means nothing on hardware).
    pub seed: Option<u64>,
    /// The effective tuner configuration (defaults filled in), as its TOML file would hold it.
    pub tuner_config: Option<serde_json::Value>,
    /// The effective plant file of the built-in emulator (only with `--iface sim`).
    pub plant: Option<serde_json::Value>,
}

impl Provenance {
    /// A header for `command`, stamped now, with nothing but the version filled in.
    pub fn new(command: &str) -> Self {
        Provenance {
            schema_version: SCHEMA_VERSION,
            eodtune_version: EODTUNE_VERSION.to_string(),
            command: command.to_string(),
            created_utc: utc_now(),
            iface: None,
            seed: None,
            tuner_config: None,
            plant: None,
        }
    }

    /// The interface; the seed is kept only for the built-in emulator.
    pub fn with_iface(mut self, iface: &str, seed: u64) -> Self {
        self.iface = Some(iface.to_string());
        self.seed = (iface == "sim").then_some(seed);
        self
    }

    /// The effective tuner configuration (anything serialisable; `None` leaves it out).
    pub fn with_tuner_config<T: Serialize>(mut self, config: &T) -> Self {
        self.tuner_config = serde_json::to_value(config).ok();
        self
    }

    /// The effective plant of the built-in emulator.
    pub fn with_plant<T: Serialize>(mut self, plant: &T) -> Self {
        self.plant = serde_json::to_value(plant).ok();
        self
    }

    /// Put the header's keys at the top level of `map` (a command's JSON result). Keys the
    /// command already set are overwritten: the header is the single source of these names.
    pub fn insert_into(&self, map: &mut serde_json::Map<String, serde_json::Value>) {
        if let Ok(serde_json::Value::Object(h)) = serde_json::to_value(self) {
            for (k, v) in h {
                map.insert(k, v);
            }
        }
    }

    /// `v` (a JSON object) with the header's keys added; other values come back unchanged.
    pub fn stamp(&self, mut v: serde_json::Value) -> serde_json::Value {
        if let serde_json::Value::Object(map) = &mut v {
            self.insert_into(map);
        }
        v
    }
}

/// Now, UTC, RFC 3339 to the second. `SOURCE_DATE_EPOCH` (seconds), when set, replaces the
/// clock so that golden tests and reproducible builds get a fixed stamp.
pub fn utc_now() -> String {
    let secs = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|s| s.trim().parse::<i64>().ok())
        .unwrap_or_else(|| {
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_secs() as i64)
                .unwrap_or(0)
        });
    rfc3339_utc(secs)
}

/// Seconds since the Unix epoch as `YYYY-MM-DDTHH:MM:SSZ` (proleptic Gregorian calendar).
pub fn rfc3339_utc(secs: i64) -> String {
    let days = secs.div_euclid(86_400);
    let tod = secs.rem_euclid(86_400);
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        tod / 3600,
        (tod / 60) % 60,
        tod % 60
    )
}

/// Days since 1970-01-01 to (year, month, day): H. Hinnant's `civil_from_days`.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_of_known_instants() {
        assert_eq!(rfc3339_utc(0), "1970-01-01T00:00:00Z");
        // `date -u -d @951782400` = 2000-02-29 00:00:00 (a leap day of a century leap year).
        assert_eq!(rfc3339_utc(951_782_400), "2000-02-29T00:00:00Z");
        // `date -u -d @1797500645` = 2026-12-17 09:44:05.
        assert_eq!(rfc3339_utc(1_797_500_645), "2026-12-17T09:44:05Z");
        assert_eq!(rfc3339_utc(-1), "1969-12-31T23:59:59Z");
    }

    #[test]
    fn header_keys_land_at_the_top_level_and_seed_only_on_sim() {
        let p = Provenance::new("tune").with_iface("can:vcan0", 7);
        assert_eq!(p.seed, None);
        let v = p.stamp(serde_json::json!({"axes": {}}));
        for k in [
            "schema_version",
            "eodtune_version",
            "created_utc",
            "command",
            "iface",
        ] {
            assert!(v.get(k).is_some(), "missing {k}: {v}");
        }
        assert!(
            v["eodtune_version"]
                .as_str()
                .unwrap()
                .starts_with(env!("CARGO_PKG_VERSION"))
        );
        let s = Provenance::new("tune").with_iface("sim", 7);
        assert_eq!(s.seed, Some(7));
    }
}
