//! Python interop runners: virtual environments with pinned third-party MAVLink tools from
//! PyPI, created once beside the build and shared by every test binary: `target/interop-venv`
//! (pymavlink), and named ones beside it for tools that keep to themselves
//! (`interop-venv-mavsdk`, `-mavsdk-grpc`, `-mavproxy`, see [`PythonEnv::named`]); and the
//! scripts of `tests/interop/` run with them.
//!
//! Creation is guarded by an OS file lock (so parallel tests and test binaries wait for one
//! another, and a killed creator releases it), and a marker file written last says which
//! requirements are installed: a venv without a marker is half made and is made again. A
//! missing registry or a failing pip fails the test with pip's output: the interop suite
//! never skips silently.

use serde_json::Value;
use std::collections::BTreeSet;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// pymavlink, the MAVLink library of ArduPilot's and PX4's Python tooling.
pub const PYMAVLINK: &str = "pymavlink==2.4.50";
/// MAVProxy (needs pymavlink); in its own venv ([`mavproxy`]) so its pymavlink pin cannot
/// move the shared one.
pub const MAVPROXY: &str = "MAVProxy==1.8.75";
/// MAVSDK's native Python binding (module `mavsdk`, ctypes over libcmavsdk); see [`mavsdk`].
pub const MAVSDK: &str = "mavsdk==4.1.0";
/// MAVSDK's classic gRPC binding with `mavsdk_server` (module `mavsdk_grpc`).
pub const MAVSDK_GRPC: &str = "mavsdk-grpc==4.0.5";

/// The marker: one requirement a line, written after pip succeeded.
const MARKER: &str = "rendezvous-requirements.txt";
/// The longest a venv creation plus pip install may take.
const INSTALL_TIMEOUT: Duration = Duration::from_secs(600);

/// A ready virtual environment.
#[derive(Debug, Clone)]
pub struct PythonEnv {
    root: PathBuf,
}

/// What a script did.
#[derive(Debug)]
pub struct ScriptRun {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
    pub elapsed: Duration,
}

impl ScriptRun {
    /// Every stdout line that is a JSON value (the scripts print one result a line).
    pub fn json_lines(&self) -> Vec<Value> {
        self.stdout.lines().filter_map(|line| serde_json::from_str(line.trim()).ok()).collect()
    }

    /// Panics with the script's output unless it exited 0.
    pub fn assert_success(&self, what: &str) {
        assert!(
            self.status.success(),
            "{what} failed ({:?}) after {:.1} s\n--- stderr ---\n{}\n--- stdout ---\n{}",
            self.status,
            self.elapsed.as_secs_f64(),
            self.stderr,
            self.stdout
        );
    }
}

/// `target/interop-venv` with pymavlink, made if needed.
pub fn pymavlink() -> PythonEnv {
    PythonEnv::with(&[PYMAVLINK])
}

/// `target/interop-venv-mavsdk` with MAVSDK's native binding.
pub fn mavsdk() -> PythonEnv {
    PythonEnv::named("mavsdk", &[MAVSDK])
}

/// `target/interop-venv-mavsdk-grpc` with MAVSDK's gRPC binding and its `mavsdk_server`.
pub fn mavsdk_grpc() -> PythonEnv {
    PythonEnv::named("mavsdk-grpc", &[MAVSDK_GRPC])
}

/// `target/interop-venv-mavproxy` with MAVProxy and the pinned pymavlink.
pub fn mavproxy() -> PythonEnv {
    PythonEnv::named("mavproxy", &[PYMAVLINK, MAVPROXY])
}

/// Where the interop scripts live (`tests/interop/`).
pub fn interop_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("interop")
}

/// The shared venv's folder: `target/interop-venv`, beside the profile folders, found from
/// the test executable (`target/<profile>/deps/<test>`) as [`crate::process::binary`] does.
pub fn venv_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("RENDEZVOUS_INTEROP_VENV") {
        return PathBuf::from(dir);
    }
    crate::process::target_dir().join("interop-venv")
}

impl PythonEnv {
    /// The shared venv with at least `requirements` (pinned `name==version`) installed;
    /// creates it or installs what is missing, under the lock. Panics with pip's output if
    /// that fails.
    pub fn with(requirements: &[&str]) -> PythonEnv {
        PythonEnv::at(venv_dir(), requirements)
    }

    /// A venv of its own beside the shared one, `<venv_dir>-<name>` (for tools whose
    /// dependencies must not mix with the shared venv's), with at least `requirements`;
    /// made, locked and marked as [`PythonEnv::with`]'s is.
    pub fn named(name: &str, requirements: &[&str]) -> PythonEnv {
        assert!(
            !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'),
            "a venv name is a plain word: {name:?}"
        );
        let shared = venv_dir();
        let mut file_name = shared.file_name().expect("the venv folder has a name").to_owned();
        file_name.push(format!("-{name}"));
        PythonEnv::at(shared.with_file_name(file_name), requirements)
    }

    fn at(root: PathBuf, requirements: &[&str]) -> PythonEnv {
        match ensure(&root, requirements) {
            Ok(()) => PythonEnv { root },
            Err(why) => panic!(
                "the interop venv {} with {requirements:?} could not be made (PyPI unreachable or pip failed); \
                 this suite needs it and does not skip:\n{why}",
                root.display()
            ),
        }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The venv's interpreter.
    pub fn python(&self) -> PathBuf {
        self.root.join("bin").join("python")
    }

    /// Runs `tests/interop/<script>` with `args`; kills it after `timeout` and panics then
    /// (with everything it printed). Exit status is the caller's to judge.
    pub fn run_script(&self, script: &str, args: &[String], timeout: Duration) -> ScriptRun {
        let path = interop_dir().join(script);
        assert!(path.exists(), "no interop script {}", path.display());
        let mut command = Command::new(self.python());
        command
            .arg(&path)
            .args(args)
            .current_dir(interop_dir())
            // No __pycache__ in the source tree; lines out as they are printed.
            .env("PYTHONDONTWRITEBYTECODE", "1")
            .env("PYTHONUNBUFFERED", "1")
            // The script chooses its MAVLink version itself.
            .env_remove("MAVLINK20")
            .env_remove("MAVLINK_DIALECT");
        let started = Instant::now();
        match run_with_timeout(command, timeout) {
            Ok(Finished { status, stdout, stderr }) => {
                ScriptRun { status, stdout, stderr, elapsed: started.elapsed() }
            }
            Err(Failure::Start(err)) => panic!("cannot start {}: {err}", self.python().display()),
            Err(Failure::Timeout { stdout, stderr }) => panic!(
                "{script} {args:?} ran over {timeout:?} and was killed\n--- stderr ---\n{stderr}\n--- stdout ---\n{stdout}"
            ),
        }
    }

    /// Runs a script that must succeed; its stdout.
    pub fn run_script_ok(&self, script: &str, args: &[String], timeout: Duration) -> String {
        let run = self.run_script(script, args, timeout);
        run.assert_success(script);
        run.stdout
    }
}

/// Makes `root` a venv with `requirements`, unless its marker says it already is one.
fn ensure(root: &Path, requirements: &[&str]) -> Result<(), String> {
    let wanted: BTreeSet<String> = requirements.iter().map(|r| r.to_string()).collect();
    if installed(root).is_some_and(|have| have.is_superset(&wanted)) {
        return Ok(());
    }
    let parent = root.parent().ok_or("the venv has no parent folder")?;
    std::fs::create_dir_all(parent).map_err(|e| format!("creating {}: {e}", parent.display()))?;
    let lock_path = root.with_extension("lock");
    let lock = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .map_err(|e| format!("opening {}: {e}", lock_path.display()))?;
    // Blocks while another test (thread or process) creates the venv; released on drop and
    // by the OS if that process dies.
    lock.lock().map_err(|e| format!("locking {}: {e}", lock_path.display()))?;

    // Someone else may have finished while we waited.
    let have = installed(root);
    if have.as_ref().is_some_and(|have| have.is_superset(&wanted)) {
        return Ok(());
    }
    let mut all = have.clone().unwrap_or_default();
    all.extend(wanted);
    if have.is_none() {
        // No marker: absent or half made. Start from nothing.
        if root.exists() {
            std::fs::remove_dir_all(root)
                .map_err(|e| format!("removing half-made {}: {e}", root.display()))?;
        }
        let python = std::env::var("RENDEZVOUS_PYTHON").unwrap_or_else(|_| "python3".into());
        let mut venv = Command::new(&python);
        venv.args(["-m", "venv"]).arg(root);
        run_logged(venv, &format!("{python} -m venv {}", root.display()))?;
    }
    // (With a marker that lacks some requirement, pip adds them to the venv as it is.)
    let mut pip = Command::new(root.join("bin").join("python"));
    pip.args(["-m", "pip", "install", "--disable-pip-version-check", "--no-input"]).args(&all);
    run_logged(pip, &format!("pip install {}", all.iter().cloned().collect::<Vec<_>>().join(" ")))?;

    // Written last, atomically: its presence means the venv is whole.
    let listing: String = all.iter().map(|r| format!("{r}\n")).collect();
    let partial = root.join(format!("{MARKER}.partial"));
    std::fs::write(&partial, listing).map_err(|e| format!("writing {}: {e}", partial.display()))?;
    std::fs::rename(&partial, root.join(MARKER)).map_err(|e| format!("writing the marker: {e}"))?;
    drop(lock);
    Ok(())
}

/// The requirements the marker lists, if the venv is whole.
fn installed(root: &Path) -> Option<BTreeSet<String>> {
    let listing = std::fs::read_to_string(root.join(MARKER)).ok()?;
    root.join("bin")
        .join("python")
        .exists()
        .then(|| listing.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::to_owned).collect())
}

/// Runs an install step; Err carries everything it printed.
fn run_logged(command: Command, what: &str) -> Result<(), String> {
    eprintln!("interop venv: {what}");
    let started = Instant::now();
    match run_with_timeout(command, INSTALL_TIMEOUT) {
        Ok(done) if done.status.success() => {
            eprintln!("interop venv: done in {:.1} s", started.elapsed().as_secs_f64());
            Ok(())
        }
        Ok(done) => Err(format!(
            "`{what}` failed ({:?})\n--- stdout ---\n{}\n--- stderr ---\n{}",
            done.status, done.stdout, done.stderr
        )),
        Err(Failure::Start(err)) => Err(format!("`{what}` did not start: {err}")),
        Err(Failure::Timeout { stdout, stderr }) => Err(format!(
            "`{what}` ran over {INSTALL_TIMEOUT:?}\n--- stdout ---\n{stdout}\n--- stderr ---\n{stderr}"
        )),
    }
}

struct Finished {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

enum Failure {
    Start(std::io::Error),
    Timeout { stdout: String, stderr: String },
}

/// Runs `command` with piped output, killing it (and reaping it) after `timeout`.
fn run_with_timeout(mut command: Command, timeout: Duration) -> Result<Finished, Failure> {
    command.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child: Child = command.spawn().map_err(Failure::Start)?;
    let drain = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut text = String::new();
            if let Some(mut pipe) = pipe {
                let mut bytes = Vec::new();
                let _ = pipe.read_to_end(&mut bytes);
                text = String::from_utf8_lossy(&bytes).into_owned();
            }
            text
        })
    };
    let stdout = drain(child.stdout.take().map(|p| Box::new(p) as Box<dyn Read + Send>));
    let stderr = drain(child.stderr.take().map(|p| Box::new(p) as Box<dyn Read + Send>));
    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Ok(Some(status)) = child.try_wait() {
            break Some(status);
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = stdout.join().unwrap_or_default();
    let stderr = stderr.join().unwrap_or_default();
    match status {
        Some(status) => Ok(Finished { status, stdout, stderr }),
        None => Err(Failure::Timeout { stdout, stderr }),
    }
}
