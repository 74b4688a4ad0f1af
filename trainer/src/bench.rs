//! `trainer bench`: medians of the optimizer's hot paths.

use anyhow::Result;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Repetitions of each measurement.
    #[arg(long, default_value_t = 20)]
    pub reps: usize,
}

pub fn run(_args: BenchArgs) -> Result<()> {
    Ok(())
}
