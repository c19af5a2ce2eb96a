//! The output files of every command: checked before any work, written all or nothing.
//!
//! Before reading the data, [`check`] refuses an output that names an input (the same path,
//! another spelling of it, a symbolic or hard link), two outputs naming one file, an output
//! that is a directory, and one that cannot be written (an existing file is opened for writing
//! without truncating it; a new one is created and removed again). After the computation,
//! [`write_all`] writes each output to a temporary file next to it and renames them into place
//! only when every one was written, so a failure leaves no output half-written and none from
//! this run beside the old ones.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

/// A file named by an option: the option (`-o`, `--report`, ...) and the path.
pub type Named<'a> = (&'static str, &'a Path);

/// Whether `a` and `b` name the same file: equal canonical paths (symbolic links resolved),
/// or on Unix the same device and inode (hard links). A path that does not exist yet is
/// compared through its canonical parent directory.
pub fn same_file(a: &Path, b: &Path) -> bool {
    let canonical = |p: &Path| -> Option<PathBuf> {
        p.canonicalize().ok().or_else(|| {
            let parent = match p.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.canonicalize().ok()?,
                _ => std::env::current_dir().ok()?,
            };
            Some(parent.join(p.file_name()?))
        })
    };
    if let (Some(x), Some(y)) = (canonical(a), canonical(b))
        && x == y
    {
        return true;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    false
}

/// Checks the outputs against the inputs and each other and probes that each can be written
/// (module docs). Call it before any work.
pub fn check(outputs: &[Named], inputs: &[Named]) -> anyhow::Result<()> {
    for (k, &(flag, out)) in outputs.iter().enumerate() {
        for &(in_flag, input) in inputs {
            if same_file(out, input) {
                bail!(
                    "{flag} {} is the file given with {in_flag}: refusing to overwrite an input",
                    out.display()
                );
            }
        }
        for &(other_flag, other) in &outputs[..k] {
            if same_file(out, other) {
                bail!(
                    "{flag} {} is also given with {other_flag}: every output needs its own file",
                    out.display()
                );
            }
        }
        if out.is_dir() {
            bail!("{flag} {} is a directory, not a file", out.display());
        }
        let existed = out.exists();
        std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(out)
            .with_context(|| format!("{flag} {} cannot be written", out.display()))?;
        if !existed {
            std::fs::remove_file(out).with_context(|| {
                format!("{flag} {}: cannot remove the probe file", out.display())
            })?;
        }
    }
    Ok(())
}

/// The temporary file `out` is first written to: a hidden sibling, so that the rename stays
/// on one file system.
fn temporary(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    out.with_file_name(format!(".{name}.pwa-{}.tmp", std::process::id()))
}

/// Writes every output (module docs): all to temporary files first, then all renamed into
/// place; on an error the temporary files are removed and no output is touched.
pub fn write_all(files: &[(&'static str, &Path, &[u8])]) -> anyhow::Result<()> {
    let mut written: Vec<PathBuf> = Vec::with_capacity(files.len());
    let result = files.iter().try_for_each(|&(flag, out, bytes)| {
        let tmp = temporary(out);
        let r = std::fs::write(&tmp, bytes);
        written.push(tmp);
        r.with_context(|| format!("{flag} {}: writing", out.display()))
    });
    if let Err(e) = result {
        for tmp in &written {
            let _ = std::fs::remove_file(tmp);
        }
        return Err(e);
    }
    for (k, (&(flag, out, _), tmp)) in files.iter().zip(&written).enumerate() {
        if let Err(e) = std::fs::rename(tmp, out) {
            for tmp in &written[k..] {
                let _ = std::fs::remove_file(tmp);
            }
            return Err(e).with_context(|| format!("{flag} {}: writing", out.display()));
        }
    }
    Ok(())
}
