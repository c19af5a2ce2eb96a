//! Writes the seed inputs of every fuzz target ([`pwa_fuzz::seeds`]) to `DIR/<target>/<name>`
//! (default `crates/pwa-fuzz/corpus`, the committed corpus that the regression test reads):
//! `cargo run -p pwa-fuzz --example write_corpus [-- DIR]`.

fn main() -> std::io::Result<()> {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/corpus").to_string());
    let dir = std::path::Path::new(&dir);
    let seeds = pwa_fuzz::seeds();
    for (target, name, bytes) in &seeds {
        let d = dir.join(target);
        std::fs::create_dir_all(&d)?;
        std::fs::write(d.join(name), bytes)?;
    }
    println!("wrote {} seed inputs under {}", seeds.len(), dir.display());
    Ok(())
}
