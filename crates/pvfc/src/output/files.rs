//! Writing output files so that they cannot lie: every file is written under a temporary name
//! in its folder and renamed into place when complete (a kill leaves the temporary, never a
//! truncated file under the final name; a symlink at the final name is replaced, not followed),
//! and an output folder holding a previous run is used only when asked to replace it.

use crate::error::Error;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The files a run writes into its output folder.
pub const RUN_FILES: &[&str] = &[
    "trajectory.csv",
    "summary.json",
    "joints.png",
    "joints.svg",
    "torque.png",
    "torque.svg",
    "control_error.png",
    "control_error.svg",
    "state_norm.png",
    "state_norm.svg",
    "scenario.toml",
    "report.html",
];

/// The temporary name of `path`: `.<name>.tmp-<pid>` beside it.
pub(crate) fn temporary(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Renames `tmp` to `path` (replacing a file or a symlink there, never following it).
pub(crate) fn replace_with(tmp: &Path, path: &Path) -> Result<(), Error> {
    std::fs::rename(tmp, path).map_err(|e| Error::output(path, e))
}

/// A file written under a temporary name; [`AtomicFile::commit`] renames it into place, and
/// dropping it uncommitted removes the temporary.
#[derive(Debug)]
pub struct AtomicFile {
    tmp: PathBuf,
    path: PathBuf,
    file: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `path` (its folder must exist). The temporary is created new: an existing
    /// file or link at the temporary name is an error, never followed.
    pub fn create(path: &Path) -> Result<Self, Error> {
        let tmp = temporary(path);
        // A leftover temporary of an earlier process with our pid is ours to replace.
        if std::fs::symlink_metadata(&tmp).is_ok() {
            std::fs::remove_file(&tmp).map_err(|e| Error::output(&tmp, e))?;
        }
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| Error::output(path, e))?;
        Ok(Self {
            tmp,
            path: path.to_path_buf(),
            file: Some(BufWriter::new(file)),
        })
    }

    /// Writes the whole of `bytes` to `path` atomically.
    pub fn write_all_to(path: &Path, bytes: &[u8]) -> Result<(), Error> {
        let mut f = Self::create(path)?;
        f.write_all(bytes).map_err(|e| Error::output(path, e))?;
        f.commit()
    }

    /// Flushes, syncs and renames the file into place.
    pub fn commit(mut self) -> Result<(), Error> {
        if let Some(w) = self.file.take() {
            let file = w
                .into_inner()
                .map_err(|e| Error::output(&self.path, e.into_error()))?;
            file.sync_all().map_err(|e| Error::output(&self.path, e))?;
        }
        replace_with(&self.tmp, &self.path)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.file {
            Some(f) => f.write(buf),
            None => Err(std::io::Error::other("file already committed")),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.file {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Makes `dir` ready for a run's files before the run starts: it must be a folder (created if
/// missing) that this process can write to. A folder that holds any of [`RUN_FILES`] holds a
/// previous run: it is refused unless `replace`, which removes those files first (links
/// removed, not followed), so that no file of the old run is left beside the new one.
pub fn prepare_output_dir(dir: &Path, replace: bool) -> Result<(), Error> {
    if let Ok(meta) = std::fs::metadata(dir) {
        if !meta.is_dir() {
            return Err(Error::invalid(
                "out",
                format!("`{}` exists and is not a folder", dir.display()),
            ));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::output(dir, e))?;
    let present: Vec<&str> = RUN_FILES
        .iter()
        .copied()
        .filter(|f| std::fs::symlink_metadata(dir.join(f)).is_ok())
        .collect();
    if !present.is_empty() {
        if !replace {
            return Err(Error::invalid(
                "out",
                format!(
                    "`{}` holds a previous run ({}); choose another folder or pass --force to replace it",
                    dir.display(),
                    present.join(", ")
                ),
            ));
        }
        for f in present {
            let p = dir.join(f);
            std::fs::remove_file(&p).map_err(|e| Error::output(&p, e))?;
        }
    }
    // Can we write here? (Checked now, not after a long run.)
    let probe = dir.join(".pvfc-write-probe");
    AtomicFile::write_all_to(&probe, b"")?;
    std::fs::remove_file(&probe).map_err(|e| Error::output(&probe, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "pvfc-files-{name}-{}-{:?}",
            std::process::id(),
            std::time::SystemTime::now()
        ));
        std::fs::create_dir_all(&d).expect("scratch folder");
        d
    }

    #[test]
    fn an_uncommitted_file_leaves_nothing_under_its_name() {
        let d = scratch("atomic");
        let p = d.join("a.txt");
        {
            let mut f = AtomicFile::create(&p).expect("creates");
            f.write_all(b"partial").expect("writes");
        }
        assert!(!p.exists());
        assert_eq!(
            std::fs::read_dir(&d).expect("lists").count(),
            0,
            "temporary removed"
        );
        AtomicFile::write_all_to(&p, b"whole").expect("writes");
        assert_eq!(std::fs::read(&p).expect("reads"), b"whole");
        std::fs::remove_dir_all(&d).expect("cleans up");
    }

    #[cfg(unix)]
    #[test]
    fn a_symlink_at_the_final_name_is_replaced_not_followed() {
        let d = scratch("link");
        let target = d.join("elsewhere.txt");
        std::fs::write(&target, b"keep me").expect("writes");
        let link = d.join("summary.json");
        std::os::unix::fs::symlink(&target, &link).expect("links");
        AtomicFile::write_all_to(&link, b"{}").expect("writes");
        assert_eq!(std::fs::read(&target).expect("reads"), b"keep me");
        assert!(!std::fs::symlink_metadata(&link)
            .expect("exists")
            .file_type()
            .is_symlink());
        std::fs::remove_dir_all(&d).expect("cleans up");
    }

    #[test]
    fn a_previous_run_is_refused_unless_replaced() {
        let d = scratch("previous");
        prepare_output_dir(&d, false).expect("an empty folder is fine");
        std::fs::write(d.join("summary.json"), b"{}").expect("writes");
        std::fs::write(d.join("joints.png"), b"").expect("writes");
        let err = prepare_output_dir(&d, false)
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("--force") && err.contains("summary.json"),
            "{err}"
        );
        prepare_output_dir(&d, true).expect("replaced");
        assert!(!d.join("summary.json").exists() && !d.join("joints.png").exists());
        let file = d.join("summary.json");
        std::fs::write(&file, b"{}").expect("writes");
        let err = prepare_output_dir(&file, true)
            .expect_err("a file")
            .to_string();
        assert!(err.contains("not a folder"), "{err}");
        std::fs::remove_dir_all(&d).expect("cleans up");
    }
}
