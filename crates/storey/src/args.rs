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
