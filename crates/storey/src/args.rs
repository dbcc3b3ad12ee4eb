//! Argument parsing the commands share.

use anyhow::{Context, Result, bail};

/// `text` as comma-separated finite numbers, between `min` and `max` of them; errors name
/// the option (`what`) and the expected `form`.
pub fn numbers(text: &str, what: &str, form: &str, min: usize, max: usize) -> Result<Vec<f64>> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>().with_context(|| format!("{what} {text}: `{t}` is not a number ({form})")))
        .collect::<Result<_>>()?;
    if v.len() < min || v.len() > max {
        bail!("{what} {text}: expected {form}");
    }
    if v.iter().any(|c| !c.is_finite()) {
        bail!("{what} {text}: the values must be finite ({form})");
    }
    Ok(v)
}

/// The robot configuration of `--robot FILE`, or the paper's robot.
pub fn robot_config(file: Option<&std::path::Path>) -> Result<storey_task::RobotConfig> {
    Ok(match file {
        Some(f) => storey_task::RobotConfig::load(f)?,
        None => storey_task::RobotConfig::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_counted_and_checked() {
        assert_eq!(numbers("1, 2.5", "--at", "X,Y", 2, 3).unwrap(), [1.0, 2.5]);
        assert!(numbers("1", "--at", "X,Y", 2, 3).unwrap_err().to_string().contains("expected X,Y"));
        assert!(numbers("1,x", "--at", "X,Y", 2, 3).unwrap_err().to_string().contains("`x` is not a number"));
        assert!(numbers("1,inf", "--at", "X,Y", 2, 3).unwrap_err().to_string().contains("finite"));
    }
}

/// `--record FILE.mcap [--record-decimation N]`, shared by the commands that can record.
#[derive(clap::Args, Debug, Clone)]
pub struct RecordArgs {
    /// Write the run as an MCAP file for Foxglove (see README, "Looking at a run").
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<std::path::PathBuf>,
    /// With `--record`: keep every n-th point of a LiDAR sweep (1 = all).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..))]
    pub record_decimation: u32,
    /// With `--record`: record every n-th sweep (default 5 in simulated runs, 2 Hz; every
    /// frame in `storey replay`).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub record_every: Option<u32>,
}

impl RecordArgs {
    /// The recorder's options; `every` is the sweep rate's default divisor.
    pub fn options(&self, every: u32) -> storey_record::RecordOptions {
        storey_record::RecordOptions {
            sweep_decimation: self.record_decimation as usize,
            sweep_every: self.record_every.unwrap_or(every) as usize,
            ..Default::default()
        }
    }

    /// Prints what a finished recording holds (stderr): messages, size, size per minute.
    pub fn report(&self, w: &storey_record::Written) {
        let Some(path) = &self.record else { return };
        let minutes = (w.span_s / 60.0).max(1e-9);
        eprintln!(
            "recorded {} messages on {} topics, {:.1} MB ({:.2} MB per minute of run; {:.1} s spent writing), to {}",
            w.messages.values().sum::<u64>(),
            w.messages.len(),
            w.bytes as f64 / 1e6,
            w.bytes as f64 / 1e6 / minutes,
            w.busy_s,
            path.display()
        );
    }
}
