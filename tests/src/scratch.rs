//! Scratch directories for tests, and the report `ground fly --report` writes into one.

use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Every directory [`scratch_dir`] handed out in this process.
static HANDED_OUT: Mutex<BTreeSet<PathBuf>> = Mutex::new(BTreeSet::new());

/// A fresh, empty directory for one test: `rendezvous-<area>-<pid>-<name>` in the temp
/// directory, emptied if an earlier process of the same id left it. Every test of the suite
/// runs in one process, so the pid alone does not tell them apart: a directory asked for
/// twice in one process (two tests of an area with the same name) is a panic.
pub fn scratch_dir(area: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rendezvous-{area}-{}-{name}", std::process::id()));
    let fresh = HANDED_OUT.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).insert(dir.clone());
    assert!(fresh, "{} is already another test's scratch directory", dir.display());
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|err| panic!("{}: {err}", dir.display()));
    dir
}

/// The report `ground fly --report` wrote into `dir`.
pub fn read_report(dir: &Path) -> Value {
    let path = dir.join("report.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|err| panic!("{}: {err}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|err| panic!("{}: {err}", path.display()))
}

/// A number of a report, or a panic naming what is there instead.
pub fn number(value: &Value) -> f64 {
    value.as_f64().unwrap_or_else(|| panic!("{value} is not a number"))
}
