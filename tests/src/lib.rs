//! Helpers for the end-to-end tests: the built plugin and `ferncap` binary, gst-launch-1.0 and
//! gst-inspect-1.0 with a private registry, the Python OSC client.

pub mod mutate;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The cargo target profile folder these tests were built in (holding `libgstferncap.so`
/// and `ferncap`), found from the test executable's path (`target/<profile>/deps/…`).
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe.parent().expect("deps folder");
    deps.parent().expect("profile folder").to_path_buf()
}

/// Path of the built plugin; panics with instructions when it has not been built.
pub fn plugin_path() -> PathBuf {
    let p = profile_dir().join("libgstferncap.so");
    assert!(
        p.exists(),
        "{} is missing: build the workspace first (make test does)",
        p.display()
    );
    p
}

/// Path of the built `ferncap` binary.
pub fn ferncap_bin() -> PathBuf {
    let p = profile_dir().join("ferncap");
    assert!(
        p.exists(),
        "{} is missing: build the workspace first (make test does)",
        p.display()
    );
    p
}

/// A scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ferncap-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch folder");
    d
}

/// A command with the plugin on GST_PLUGIN_PATH and a private registry file, so the tests
/// see exactly the plugin this build made (not an installed or stale one).
pub fn gst_command(program: &str) -> Command {
    let mut c = Command::new(program);
    let dir = plugin_path()
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let registry =
        std::env::temp_dir().join(format!("ferncap-e2e-registry-{}.bin", std::process::id()));
    c.env("GST_PLUGIN_PATH", dir)
        .env("GST_REGISTRY", registry)
        .env("GST_REGISTRY_FORK", "no");
    c
}

/// Runs a command and returns its output, failing the test with its stderr when it fails.
pub fn run_ok(mut c: Command, what: &str) -> Output {
    let out = c
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot run: {e}"));
    assert!(
        out.status.success(),
        "{what} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `gst-launch-1.0 -q -e <launch>` (the launch string split on white space, as a shell would).
pub fn gst_launch(launch: &str) -> Output {
    let mut c = gst_command("gst-launch-1.0");
    c.arg("-q").arg("-e");
    c.args(launch.split_whitespace());
    run_ok(c, &format!("gst-launch-1.0 {launch}"))
}

/// A small model of the default actor on helmet-wide, trained once per test binary with the
/// `ferncap train` command.
pub fn small_model() -> PathBuf {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let dir = scratch("model");
            let out = dir.join("small.ferns");
            let mut c = Command::new(ferncap_bin());
            c.args([
                "train",
                "--design",
                "basic",
                "--rig",
                "default",
                "--cameras",
                "helmet-wide",
                "--viewpoints",
                "24",
                "--stages",
                "5",
                "--ferns",
                "60",
                "--points",
                "500",
            ]);
            c.arg("--out").arg(&out);
            run_ok(c, "ferncap train");
            out
        })
        .clone()
}

/// The Python interpreter with python-osc: `$FERNCAP_PYTHON` (CI sets it, and then it must
/// work), else `python3` if it can import pythonosc. `None` (with the reason printed) when
/// there is none, so the test can skip.
pub fn python_osc() -> Option<PathBuf> {
    let (py, required) = match std::env::var_os("FERNCAP_PYTHON") {
        Some(p) => (PathBuf::from(p), true),
        None => (PathBuf::from("python3"), false),
    };
    let ok = Command::new(&py)
        .args(["-c", "import pythonosc"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if ok {
        return Some(py);
    }
    assert!(
        !required,
        "FERNCAP_PYTHON={} cannot import pythonosc",
        py.display()
    );
    eprintln!("skipped: no Python with python-osc (pip install python-osc, or set FERNCAP_PYTHON)");
    None
}

/// The folder of the test scripts (`tests/scripts`).
pub fn scripts_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts")
}

/// Serialises the heavy tests (each renders and tracks on every core), so that live
/// pipelines get the CPU they need and tests do not time each other out.
pub fn heavy() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// The Khronos glTF validator (npm `gltf-validator`): `(node, NODE_PATH)`.
/// `$FERNCAP_GLTF_VALIDATOR` names the `node_modules` folder holding it (CI sets it, and then
/// it must work); otherwise `target/gltf-validator/node_modules` (where `.ci/run` installs it)
/// is tried. `None` (with the reason printed) when there is none, so the test can skip.
pub fn gltf_validator() -> Option<(PathBuf, PathBuf)> {
    let (dir, required) = match std::env::var_os("FERNCAP_GLTF_VALIDATOR") {
        Some(p) => (PathBuf::from(p), true),
        None => (
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/gltf-validator/node_modules"),
            false,
        ),
    };
    let node = PathBuf::from("node");
    let ok = Command::new(&node)
        .env("NODE_PATH", &dir)
        .args(["-e", "require('gltf-validator')"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if ok {
        return Some((node, dir));
    }
    assert!(
        !required,
        "FERNCAP_GLTF_VALIDATOR={}: node cannot load gltf-validator from there",
        dir.display()
    );
    eprintln!(
        "skipped: no glTF validator (npm install --prefix target/gltf-validator gltf-validator, \
         or set FERNCAP_GLTF_VALIDATOR to its node_modules folder)"
    );
    None
}

/// Runs the glTF validator on `file`; returns its issues report (JSON) and whether it found no
/// errors.
pub fn validate_gltf(validator: &(PathBuf, PathBuf), file: &Path) -> (serde_json::Value, bool) {
    let out = Command::new(&validator.0)
        .env("NODE_PATH", &validator.1)
        .arg(scripts_dir().join("validate_gltf.js"))
        .arg(file)
        .output()
        .expect("run node");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "validator output is not JSON ({e}): {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (report, out.status.success())
}
