//! The Rust side of `python/bench/bench_select.py`: times `pwa_select::select` on a loss matrix
//! read from a `.npy` file, with the settings `hybrid_pwa.select(loss, s)` uses (`modes = s`,
//! defaults otherwise), and prints one line per run: `wall_seconds library_seconds
//! integer_cost`. `ORDER` is `C` (row-major, the default) or `F` (the matrix is solved from a
//! column-major copy, as a Fortran-ordered numpy array is).
//!
//! ```text
//! cargo run --release -p pwa-py --example select_timing -- LOSS.npy S RUNS [ORDER]
//! ```

use std::time::Instant;

use pwa_select::SelectConfig;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: select_timing LOSS.npy S RUNS [C|F]";
    let path = args.next().ok_or(usage)?;
    let s: usize = args.next().ok_or(usage)?.parse()?;
    let runs: usize = args.next().ok_or(usage)?.parse()?;
    let mut loss = pwa_core::io::load_matrix(std::path::Path::new(&path))?;
    match args.next().as_deref() {
        None | Some("C") => {}
        Some("F") => {
            // The same matrix, stored column-major.
            loss = loss.t().as_standard_layout().into_owned().reversed_axes();
        }
        Some(other) => return Err(format!("ORDER must be C or F, got {other}").into()),
    }
    let config = SelectConfig {
        modes: s,
        ..SelectConfig::default()
    };
    for _ in 0..runs {
        let start = Instant::now();
        let sel = pwa_select::select(loss.view(), &config)?;
        let wall = start.elapsed().as_secs_f64();
        println!("{wall:.9} {:.9} {:?}", sel.seconds, sel.integer_cost);
    }
    Ok(())
}
