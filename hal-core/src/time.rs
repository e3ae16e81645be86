//! Time without an operating system: [`Timestamp`], a receive time on the wall clock, and
//! [`MonotonicClock`], the clock the gateway measures its deadlines on.
//!
//! With the `std` feature, `Timestamp::now` reads `std::time::SystemTime`, a `Timestamp`
//! converts from and to a `SystemTime`, and `std_monotonic` is the monotonic clock on
//! `std::time::Instant`.

use core::time::Duration;

/// A time on the wall clock, as the time since the UNIX epoch (1970-01-01 00:00:00 UTC):
/// when a backend received a frame ([`RxFrame::timestamp`](crate::io::RxFrame::timestamp),
/// [`TickSample::rx_time`](crate::types::TickSample::rx_time)).
///
/// `std::time::SystemTime` is not in `core`; this is the portable form of it. With the `std`
/// feature, `Timestamp::from(system_time)` and `SystemTime::from(timestamp)` convert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(Duration);

impl Timestamp {
    /// The UNIX epoch itself.
    pub const UNIX_EPOCH: Timestamp = Timestamp(Duration::ZERO);

    /// The time `since_epoch` after the UNIX epoch.
    pub const fn from_unix(since_epoch: Duration) -> Timestamp {
        Timestamp(since_epoch)
    }

    /// The time since the UNIX epoch.
    pub const fn since_unix_epoch(self) -> Duration {
        self.0
    }

    /// How long after `earlier` this is; `None` if `earlier` is later (as
    /// `SystemTime::duration_since` fails then).
    pub fn checked_duration_since(self, earlier: Timestamp) -> Option<Duration> {
        self.0.checked_sub(earlier.0)
    }

    /// `d` later, if that can be represented.
    pub fn checked_add(self, d: Duration) -> Option<Timestamp> {
        self.0.checked_add(d).map(Timestamp)
    }

    /// `d` earlier, if that is not before the epoch.
    pub fn checked_sub(self, d: Duration) -> Option<Timestamp> {
        self.0.checked_sub(d).map(Timestamp)
    }
}

#[cfg(feature = "std")]
impl Timestamp {
    /// The wall clock now (`SystemTime::now()`).
    pub fn now() -> Timestamp {
        Timestamp::from(std::time::SystemTime::now())
    }
}

/// A time before the UNIX epoch (a badly set clock) becomes the epoch itself.
#[cfg(feature = "std")]
impl From<std::time::SystemTime> for Timestamp {
    fn from(t: std::time::SystemTime) -> Timestamp {
        Timestamp(t.duration_since(std::time::UNIX_EPOCH).unwrap_or_default())
    }
}

/// Exact for every time a `SystemTime` can hold; a later one (`Timestamp::from_unix` of
/// hundreds of billions of years) becomes the latest whole second the platform's `SystemTime`
/// holds.
#[cfg(feature = "std")]
impl From<Timestamp> for std::time::SystemTime {
    fn from(t: Timestamp) -> std::time::SystemTime {
        let epoch = std::time::UNIX_EPOCH;
        let at = |secs: u64| epoch.checked_add(Duration::from_secs(secs));
        if let Some(exact) = epoch.checked_add(t.0) {
            return exact;
        }
        // Largest representable whole second: `lo` is representable, `hi` is not.
        let (mut lo, mut hi) = (0u64, t.0.as_secs().saturating_add(1));
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if at(mid).is_some() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        at(lo).unwrap_or(epoch)
    }
}

/// A monotonic clock: the time since an arbitrary fixed origin, never going backwards. The
/// gateway measures `read_tick`'s deadline on it
/// ([`Gateway::with_clock`](crate::gateway::Gateway::with_clock)); on a bare-metal target it
/// reads a free-running timer.
pub type MonotonicClock = fn() -> Duration;

/// The monotonic clock on `std::time::Instant`: the time since the first call in this
/// process.
#[cfg(feature = "std")]
pub fn std_monotonic() -> Duration {
    static ORIGIN: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    ORIGIN.get_or_init(std::time::Instant::now).elapsed()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_order_and_subtract_like_system_times() {
        let a = Timestamp::from_unix(Duration::from_millis(1500));
        let b = a.checked_add(Duration::from_millis(250)).unwrap();
        assert!(b > a);
        assert_eq!(
            b.checked_duration_since(a),
            Some(Duration::from_millis(250))
        );
        assert_eq!(a.checked_duration_since(b), None);
        assert_eq!(
            Timestamp::UNIX_EPOCH.checked_sub(Duration::from_nanos(1)),
            None
        );
        assert_eq!(b.since_unix_epoch(), Duration::from_millis(1750));
    }

    #[cfg(feature = "std")]
    #[test]
    fn system_times_round_trip_and_out_of_range_saturates() {
        use std::time::{SystemTime, UNIX_EPOCH};
        let now = SystemTime::now();
        assert_eq!(SystemTime::from(Timestamp::from(now)), now);
        let before_epoch = UNIX_EPOCH - Duration::from_secs(5);
        assert_eq!(Timestamp::from(before_epoch), Timestamp::UNIX_EPOCH);
        let far = SystemTime::from(Timestamp::from_unix(Duration::MAX));
        assert!(far > now);
        let t = std_monotonic();
        assert!(std_monotonic() >= t);
    }
}
