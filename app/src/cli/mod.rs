//! Headless subcommands, and what they share: how an error is printed, the
//! exit status a failure asks for, seed ranges.

pub mod calibrate;
pub mod dataset;
pub mod demo_check;
pub mod emulate;
pub mod export;
pub mod grasp_check;
pub mod hands;
pub mod import;
pub mod keypoints_csv;
pub mod latent;
pub mod live_view;
pub mod motion;
pub mod plan_grasps;
pub mod record;
pub mod record_lab;
pub mod retarget;
pub mod rollout;
pub mod rollout_lab;
pub mod sim;
pub mod task;
pub mod task_plan;
pub mod train_policy;
pub mod train_torque;

/// A failure that asks for its own exit status (`record` interrupted by a
/// signal exits 128 + its number, as a shell expects).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    pub exit_code: u8,
    pub message: String,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Failure {}

/// The exit status for `e`: a [`Failure`]'s anywhere in its chain, else 1.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    e.chain()
        .find_map(|c| c.downcast_ref::<Failure>())
        .map_or(1, |f| f.exit_code)
}

/// `e` and its causes on one line, `what: why: cause`, each said once: a
/// cause whose text the error above it already shows is left out (library
/// errors such as `"{path}: {source}"` print their source themselves, and
/// anyhow's `{:#}` would then print it twice: "X: X").
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    let mut above = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !above.contains(&text) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
        above = text;
    }
    line
}

/// A grasp aim as the planners print it: gesture, roll, the offset in mm,
/// squeeze and f_d.
pub fn aim_text(
    gesture: &str,
    roll_deg: f64,
    offset_m: [f64; 3],
    squeeze: f64,
    force_n: Option<f64>,
) -> String {
    format!(
        "{gesture} roll {roll_deg:.0}° offset ({:.0}, {:.0}, {:.0}) mm squeeze {squeeze:.2} f_d {}",
        offset_m[0] * 1e3,
        offset_m[1] * 1e3,
        offset_m[2] * 1e3,
        force_n.map_or_else(|| "default".to_owned(), |f| format!("{f} N"))
    )
}

/// The seeds of `count` runs that start at `first` and count up, refused
/// (with the largest first seed that fits) when they would pass `u64::MAX`
/// rather than wrap around to 0.
pub fn seed_range(first: u64, count: usize) -> anyhow::Result<std::ops::RangeInclusive<u64>> {
    let span = (count.max(1) - 1) as u64;
    match first.checked_add(span) {
        Some(last) => Ok(first..=last),
        None => anyhow::bail!(
            "--seed {first} with {count} episodes needs seeds past {} (the largest): \
             use --seed {} or less, or fewer episodes",
            u64::MAX,
            u64::MAX - span
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_in_its_parents_text_is_printed_once() {
        let io = std::io::Error::from(std::io::ErrorKind::AlreadyExists);
        let text = io.to_string();
        // A library error that shows its source and also exposes it.
        #[derive(Debug)]
        struct AtPath(std::io::Error);
        impl std::fmt::Display for AtPath {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "out.mcap: {}", self.0)
            }
        }
        impl std::error::Error for AtPath {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.0)
            }
        }
        let e = anyhow::Error::new(AtPath(io)).context("starting the recording");
        assert_eq!(format!("{e:#}").matches(&text).count(), 2, "{e:#}");
        assert_eq!(
            error_line(&e),
            format!("starting the recording: out.mcap: {text}")
        );
        // Causes that add something are all kept.
        let e = anyhow::anyhow!("disk full").context("episode 2");
        assert_eq!(error_line(&e), "episode 2: disk full");
    }

    #[test]
    fn a_failure_carries_its_exit_code_through_context() {
        let e = anyhow::Error::new(Failure {
            exit_code: 143,
            message: "interrupted".into(),
        })
        .context("record");
        assert_eq!(exit_code(&e), 143);
        assert_eq!(exit_code(&anyhow::anyhow!("plain")), 1);
    }

    #[test]
    fn seed_ranges_stop_at_the_largest_seed_instead_of_wrapping() {
        assert_eq!(seed_range(5, 3).unwrap(), 5..=7);
        assert_eq!(seed_range(u64::MAX, 1).unwrap(), u64::MAX..=u64::MAX);
        assert_eq!(
            seed_range(u64::MAX - 1, 2).unwrap(),
            u64::MAX - 1..=u64::MAX
        );
        let e = seed_range(u64::MAX, 2).unwrap_err().to_string();
        assert!(e.contains("--seed 18446744073709551614 or less"), "{e}");
    }
}
