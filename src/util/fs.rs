//! Files: written so they are never seen half-written (beside, sync, rename into place), and
//! config files read with errors that name the file.

use crate::error::{Error, Result, io_error};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` via a temporary file in the same folder and a rename, so a reader
/// (or a run interrupted mid-write) sees the old file or the new one, never a torn one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

/// Reads the config file `path` and parses its text with `parse` (whose message names the
/// key); returns the text too. A read failure is [`Error::Io`], a parse failure
/// [`Error::Config`] naming the file.
pub fn read_config<T>(path: &Path, parse: impl FnOnce(&str) -> std::result::Result<T, String>) -> Result<(String, T)> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, &e))?;
    let value = parse(&text).map_err(|message| Error::Config { file: path.display().to_string(), message })?;
    Ok((text, value))
}
