//! `mountsim paper`: the paper's comparisons from the engine's own runs.

use std::path::PathBuf;

use mountsim::engine::EngineKind;
use mountsim::report::paper::{reproduce, PaperError, PaperOptions, MODELS};

#[derive(Debug, clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct PaperArgs {
    /// Where the bags, figures, CSVs and summary go.
    #[arg(long, default_value = "paper")]
    out: PathBuf,
    #[arg(long, value_enum, default_value_t = super::EngineArg::Rapier)]
    engine: super::EngineArg,
    /// Length of each chirp, s (the paper's: 10).
    #[arg(long, default_value_t = 10.0)]
    chirp_seconds: f64,
    /// Samples per Welch segment.
    #[arg(long, default_value_t = 8192)]
    nperseg: usize,
    /// Replace an earlier run in --out (a folder holding anything else is never written to).
    #[arg(long)]
    force: bool,
}

pub fn paper(args: &PaperArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.chirp_seconds.is_finite() && args.chirp_seconds >= 1.0,
        "--chirp-seconds {}: need at least 1 s",
        args.chirp_seconds
    );
    let options = PaperOptions {
        engine: args.engine.into(),
        chirp_s: args.chirp_seconds,
        nperseg: args.nperseg,
        overwrite: args.force,
        ..PaperOptions::new(&args.out)
    };
    let bar = indicatif::ProgressBar::new(2 * MODELS.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} runs {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{} engine", EngineKind::from(args.engine).name()));
    let summary = reproduce(&options, |model, done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(format!("{model} done"));
    });
    bar.finish_and_clear();
    let summary = summary.map_err(|e| match &e {
        PaperError::Output { why, .. } if why.contains("not asked for") => {
            anyhow::anyhow!("{e} (--force replaces it)")
        }
        _ => e.into(),
    })?;
    print!("{}", summary.to_markdown());
    println!("written to {}", args.out.display());
    Ok(())
}
