//! What a user reads: tables on the terminal, CSV files and plots.

pub mod paper;
pub mod plot;
pub mod response;
pub mod runup;

use std::io::Write;
use std::path::Path;

use mountsim_model::linear::Frf;

/// Writes `frequency_hz,magnitude,phase_deg` rows.
pub fn write_frf_csv(path: &Path, frf: &Frf) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(out, "frequency_hz,magnitude,phase_deg")?;
    for ((f, m), p) in frf
        .frequencies_hz
        .iter()
        .zip(frf.magnitude())
        .zip(frf.phase_deg())
    {
        writeln!(out, "{f},{m:e},{p}")?;
    }
    out.flush()
}
