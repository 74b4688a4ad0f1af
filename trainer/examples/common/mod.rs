//! Command-line helpers shared by the examples: `--name value` flags and the positional
//! arguments around them.

#![allow(dead_code)]

/// The command line after the program name.
pub fn args() -> Vec<String> {
    std::env::args().skip(1).collect()
}

/// The number after `--name`, or `default` where the flag is absent; a flag without a value,
/// or with one that is not a number, is an error.
pub fn flag(args: &[String], name: &str, default: f64) -> anyhow::Result<f64> {
    match args.iter().position(|a| a == name) {
        Some(k) => {
            let v = args
                .get(k + 1)
                .ok_or_else(|| anyhow::anyhow!("{name} needs a value"))?;
            v.parse().map_err(|e| anyhow::anyhow!("{name} {v}: {e}"))
        }
        None => Ok(default),
    }
}

/// The arguments that are neither a flag nor a flag's value.
pub fn positional(args: &[String]) -> Vec<&str> {
    args.iter()
        .enumerate()
        .filter(|(k, a)| !a.starts_with("--") && (*k == 0 || !args[k - 1].starts_with("--")))
        .map(|(_, a)| a.as_str())
        .collect()
}

/// How far `q` lies outside the box `bounds` (per coordinate `[low, high]`), the largest
/// coordinate's excess; 0 inside.
pub fn outside(q: &[f64], bounds: &[(f64, f64)]) -> f64 {
    q.iter()
        .zip(bounds)
        .map(|(&x, &(lo, hi))| (lo - x).max(x - hi).max(0.0))
        .fold(0.0, f64::max)
}
