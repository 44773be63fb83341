//! The Rerun CLI of the `rerun` crate's version, for reading recordings back: installed from
//! PyPI (`rerun-sdk`, the version pinned in the workspace Cargo.toml) once into a venv
//! beside the build (`target/py/rerun-sdk-X.Y.Z`, under a lock, so parallel tests install it
//! once) and reused. Without python3 or PyPI a test that needs it fails and says why.
//! [`chunks`] and [`scalar_rows`] read what `rerun rrd print` prints.

use std::fs::File;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const CLI_TIMEOUT: Duration = Duration::from_secs(60);

/// `X.Y.Z` from `rerun = { version = "=X.Y.Z", … }` in the workspace Cargo.toml.
pub fn rerun_crate_version() -> String {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("rerun ") || l.trim_start().starts_with("rerun="))
        .unwrap_or_else(|| panic!("no `rerun` dependency in {}", manifest.display()));
    let after = &line[line.find("version").expect("rerun has a version") + "version".len()..];
    let quoted: Vec<&str> = after.split('"').collect();
    quoted[1].trim_start_matches('=').to_owned()
}

/// Runs a command with a deadline; the output, or a panic that says what and why.
pub fn run(command: &mut Command, what: &str) -> Output {
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|err| panic!("cannot run {what} ({command:?}): {err}"));
    // Read both pipes on threads so a chatty child cannot block on a full pipe.
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let out = std::thread::spawn(move || {
        let mut buf = Vec::new();
        stdout.read_to_end(&mut buf).ok();
        buf
    });
    let err = std::thread::spawn(move || {
        let mut buf = Vec::new();
        stderr.read_to_end(&mut buf).ok();
        buf
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > CLI_TIMEOUT * 5 {
            child.kill().ok();
            child.wait().ok();
            panic!("{what} did not finish within {:?} ({command:?})", CLI_TIMEOUT * 5);
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output { status, stdout: out.join().unwrap(), stderr: err.join().unwrap() }
}

pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The `rerun` CLI of the crate's version, installed from PyPI into
/// `target/py/rerun-sdk-{version}` the first time (under a lock, so parallel test binaries
/// install it once).
pub fn rerun_cli() -> PathBuf {
    let version = rerun_crate_version();
    let version = version.as_str();
    let py = crate::process::target_dir().join("py");
    std::fs::create_dir_all(&py).unwrap();
    let venv = py.join(format!("rerun-sdk-{version}"));
    let cli = venv.join("bin").join("rerun");
    let ready = venv.join(".ready");
    let lock = File::create(py.join(format!("rerun-sdk-{version}.lock"))).unwrap();
    lock.lock().unwrap();
    if ready.exists() {
        return cli;
    }
    eprintln!("installing the Rerun CLI (PyPI rerun-sdk=={version}) into {}", venv.display());
    if venv.exists() {
        std::fs::remove_dir_all(&venv).unwrap();
    }
    let made = run(Command::new("python3").args(["-m", "venv"]).arg(&venv), "python3 -m venv");
    assert!(
        made.status.success(),
        "cannot create a Python venv at {} (python3 with the venv module is needed to verify Rerun \
         recordings): {}",
        venv.display(),
        text(&made.stderr)
    );
    // The CLI is a self-contained executable: its Python dependencies (numpy, pyarrow) are not
    // needed for `rerun rrd …`.
    let installed = run(
        Command::new(venv.join("bin").join("python")).args([
            "-m",
            "pip",
            "install",
            "--disable-pip-version-check",
            "--no-input",
            "--timeout",
            "30",
            "--retries",
            "2",
            "--no-deps",
            &format!("rerun-sdk=={version}"),
        ]),
        "pip install rerun-sdk",
    );
    assert!(
        installed.status.success(),
        "cannot install rerun-sdk=={version} from PyPI into {} (needed to verify the Rerun \
         recording; is PyPI reachable?):\n{}{}",
        venv.display(),
        text(&installed.stdout),
        text(&installed.stderr)
    );
    let reported = run(Command::new(&cli).arg("--version"), "rerun --version");
    let reported = text(&reported.stdout);
    assert!(
        reported.starts_with(&format!("rerun-cli {version} ")),
        "{} reports {reported:?}, not version {version}",
        cli.display()
    );
    let analytics = run(Command::new(&cli).args(["analytics", "disable"]), "rerun analytics disable");
    assert!(analytics.status.success(), "rerun analytics disable: {}", text(&analytics.stderr));
    std::fs::write(&ready, reported).unwrap();
    cli
}

/// One chunk as `rerun rrd print -v` summarises it.
#[derive(Debug)]
pub struct ChunkSummary {
    /// Without the leading `/`.
    pub entity: String,
    pub rows: usize,
    /// `Archetype:component`.
    pub columns: Vec<String>,
}

/// Every chunk of a recording: lines like `Chunk(…) with 516 rows (9.8 KiB) - /plots/1/…
/// - data columns: [/plots/1/…@Scalars:scalars]`.
pub fn chunks(cli: &Path, rrd: &Path) -> Vec<ChunkSummary> {
    let printed = run(Command::new(cli).args(["rrd", "print", "-v"]).arg(rrd), "rerun rrd print -v");
    assert!(printed.status.success(), "rerun rrd print {}: {}", rrd.display(), text(&printed.stderr));
    text(&printed.stdout)
        .lines()
        .filter(|l| l.starts_with("Chunk("))
        .map(|line| {
            let parts: Vec<&str> = line.split(" - ").collect();
            assert!(parts.len() >= 3, "unexpected `rrd print -v` line: {line}");
            let rows = parts[0].split_whitespace().nth(2).and_then(|n| n.parse().ok());
            let columns = parts[2].trim_start_matches("data columns: [").trim_end_matches(']');
            ChunkSummary {
                entity: parts[1].trim().trim_start_matches('/').to_owned(),
                rows: rows.unwrap_or_else(|| panic!("no row count in: {line}")),
                columns: columns
                    .split_whitespace()
                    .filter_map(|c| c.split('@').nth(1))
                    .map(str::to_owned)
                    .collect(),
            }
        })
        .collect()
}

/// Rows of `entity` that hold `component`, over all its chunks.
pub fn rows_with(chunks: &[ChunkSummary], entity: &str, component: &str) -> usize {
    chunks
        .iter()
        .filter(|c| c.entity == entity && c.columns.iter().any(|k| k == component))
        .map(|c| c.rows)
        .sum()
}

/// An ISO 8601 duration as rerun prints `sim_time` (`P0D`, `PT9.30056308S`, `PT1M2.5S`). [s]
pub fn iso_duration_s(text: &str) -> Option<f64> {
    let (sign, rest) = match text.strip_prefix('-') {
        Some(rest) => (-1.0, rest),
        None => (1.0, text),
    };
    if rest == "P0D" {
        return Some(0.0);
    }
    let mut rest = rest.strip_prefix("PT")?;
    let mut total = 0.0;
    for (unit, scale) in [('H', 3600.0), ('M', 60.0), ('S', 1.0)] {
        if let Some(k) = rest.find(unit) {
            total += rest[..k].parse::<f64>().ok()? * scale;
            rest = &rest[k + 1..];
        }
    }
    rest.is_empty().then_some(sign * total)
}

/// The temporal scalar rows of `entity`: (mission time, values), from `rerun rrd print -vvv`.
pub fn scalar_rows(cli: &Path, rrd: &Path, entity: &str) -> Vec<(f64, Vec<f64>)> {
    let printed = run(
        Command::new(cli).args(["rrd", "print", "-vvv", "--entity", &format!("/{entity}")]).arg(rrd),
        "rerun rrd print -vvv",
    );
    assert!(printed.status.success(), "rerun rrd print {}: {}", rrd.display(), text(&printed.stderr));
    let mut rows: Vec<(f64, Vec<f64>)> = text(&printed.stdout)
        .lines()
        .filter(|l| l.contains(" row_"))
        .filter_map(|line| {
            let fields: Vec<&str> =
                line.split('┆').map(|f| f.trim_matches(|c: char| c == '│' || c.is_whitespace())).collect();
            let [_, time, values] = fields.as_slice() else { return None };
            let time = iso_duration_s(time)?;
            let values = values.strip_prefix('[')?.strip_suffix(']')?;
            let values: Option<Vec<f64>> = values.split(", ").map(|v| v.parse().ok()).collect();
            Some((time, values?))
        })
        .collect();
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    rows
}
