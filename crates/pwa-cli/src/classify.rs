//! `pwa classify`: the mode of every sample of new data, by the library call
//! [`pwa_core::PwaModel::classify`]: the region of each regressor (input/output form), or of
//! the state estimated from the measured outputs with the model's recorded window and the
//! input (state-space form). Column defaults as for `pwa predict`.

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::output;
use crate::predict::{DataArgs, Loaded, check_output, load};

/// Arguments of `pwa classify`.
#[derive(clap::Args, Debug)]
pub struct ClassifyArgs {
    /// The model and the data.
    #[command(flatten)]
    pub data: DataArgs,
    /// Where to write the modes: CSV with columns trial, t, mode.
    #[arg(short = 'o', long, value_name = "FILE")]
    pub output: PathBuf,
}

/// Runs `pwa classify`.
pub fn run(args: ClassifyArgs) -> anyhow::Result<usize> {
    check_output(&args.data, &args.output)?;
    let Loaded { model, data, .. } = load(&args.data)?;
    let c = model.classify(&data)?;
    let mut csv = String::from("trial,t,mode\n");
    for (&(k, t), m) in c.origin.iter().zip(&c.modes) {
        writeln!(csv, "{k},{t},{m}")?;
    }
    output::write_all(&[("-o", &args.output, csv.as_bytes())])?;
    Ok(0)
}
