//! The host against real plugins: the example cdylib built by the workspace, the README's C
//! example built here with `cc`, and broken variants of it.

use std::path::{Path, PathBuf};
use std::process::Command;

use ferncap_retarget::host::{Error, Plugin, built_library};

fn names(n: &[&str]) -> Vec<String> {
    n.iter().map(|s| s.to_string()).collect()
}

fn arkit() -> PathBuf {
    built_library("ferncap_retarget_arkit").unwrap_or_else(|| {
        panic!(
            "libferncap_retarget_arkit.so is not built next to this test: build the workspace first \
             (make test does, or `cargo build --release -p ferncap-retarget-arkit`)"
        )
    })
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ferncap-retarget-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The C example of the README (the ```c block after its marker).
fn readme_c_example() -> String {
    let readme = Path::new(env!("CARGO_MANIFEST_DIR")).join("../README.md");
    let text = std::fs::read_to_string(&readme).unwrap();
    let marker = "<!-- ferncap_retarget_v1 C example -->";
    let start = text.find(marker).expect("README has the C example marker");
    let rest = &text[start..];
    let code = rest.find("```c\n").expect("a ```c block after the marker") + 5;
    let end = rest[code..].find("```").expect("the block ends");
    rest[code..code + end].to_string()
}

/// Compiles C source into a shared library with `cc` (warnings are errors for the README's
/// example, not for the broken variants, which may leave a function unused).
fn build_c(dir: &Path, name: &str, source: &str) -> PathBuf {
    let c = dir.join(format!("{name}.c"));
    std::fs::write(&c, source).unwrap();
    let so = dir.join(format!("lib{name}.so"));
    let include = Path::new(env!("CARGO_MANIFEST_DIR")).join("include");
    let out = Command::new("cc")
        .args(["-shared", "-fPIC", "-O2", "-Wall"])
        .args(if name == "mouth" {
            &["-Werror"][..]
        } else {
            &[]
        })
        .arg("-I")
        .arg(&include)
        .arg(&c)
        .arg("-o")
        .arg(&so)
        .output()
        .expect("cc runs");
    assert!(
        out.status.success(),
        "cc {name}.c failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    so
}

fn variant(base: &str, from: &str, to: &str) -> String {
    assert!(base.contains(from), "the C example has no {from:?}");
    base.replacen(from, to, 1)
}

#[test]
fn the_example_plugin_maps_ict_to_arkit_52() {
    let p = Plugin::load(&arkit()).unwrap();
    assert_eq!(p.name(), "arkit-52");
    let src = names(&[
        "jawOpen",
        "mouthClose",
        "eyeBlink_L",
        "browInnerUp_L",
        "browInnerUp_R",
    ]);
    let mut inst = p.instantiate("blink-gain=2", &src).unwrap();
    assert_eq!(inst.targets().len(), 52);
    assert_eq!(inst.targets()[0], "eyeBlinkLeft");
    let pose = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let out = inst
        .process(&[0.2, 0.6, 0.3, 0.1, 0.5], &pose)
        .unwrap()
        .to_vec();
    let at = |n: &str| out[inst.targets().iter().position(|t| t == n).unwrap()];
    assert_eq!(at("jawOpen"), 0.2);
    assert_eq!(at("mouthClose"), 0.2, "limited by jawOpen");
    assert_eq!(at("eyeBlinkLeft"), 0.6);
    assert_eq!(at("browInnerUp"), 0.5);
    assert_eq!(at("tongueOut"), 0.0);
    // wrong input length is refused before the plugin sees it
    let e = inst.process(&[0.0; 4], &pose).unwrap_err();
    assert!(e.to_string().contains("4 weights for 5"), "{e}");
}

#[test]
fn plugin_failures_are_errors_not_crashes() {
    let p = Plugin::load(&arkit()).unwrap();
    let src = names(&["jawOpen"]);
    let pose = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let e = p.instantiate("blink-gain=fast", &src).err().unwrap();
    assert!(
        matches!(e, Error::Create(..)) && e.to_string().contains("blink-gain"),
        "{e}"
    );
    let e = p.instantiate("test-fail=create", &src).err().unwrap();
    assert!(e.to_string().contains("refusing"), "{e}");
    for (cfg, want) in [
        ("test-fail=error", "failing on purpose"),
        // a panic inside the plugin is caught there and reported, not unwound into the host
        ("test-fail=panic", "panic in process: test-fail=panic"),
        (
            "test-fail=nan",
            "non-finite value NaN for target \"eyeBlinkLeft\"",
        ),
        ("test-fail=count", "wrote 51 values for 52 targets"),
    ] {
        let mut inst = p.instantiate(cfg, &src).unwrap();
        let e = inst.process(&[0.5], &pose).unwrap_err();
        assert!(e.to_string().contains(want), "{cfg}: {e}");
        // the instance stays usable: the same error again, no crash
        assert!(inst.process(&[0.5], &pose).is_err());
    }
    let e = p.instantiate("ok", &names(&["a\0b"])).err().unwrap();
    assert!(e.to_string().contains("NUL"), "{e}");
}

#[test]
fn the_readme_c_example_builds_and_runs() {
    let dir = scratch("readme");
    let so = build_c(&dir, "mouth", &readme_c_example());
    let p = Plugin::load(&so).unwrap();
    assert_eq!(p.name(), "mouth");
    let src = names(&["mouthSmile_L", "jawOpen", "mouthSmile_R"]);
    let mut inst = p.instantiate("", &src).unwrap();
    assert_eq!(
        inst.targets(),
        &["MouthOpen".to_string(), "Smile".to_string()]
    );
    let out = inst
        .process(&[0.2, 0.7, 0.6], &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        .unwrap();
    assert_eq!(out, &[0.7, 0.4]);
    let e = p.instantiate("", &names(&["eyeBlink_L"])).err().unwrap();
    assert!(e.to_string().contains("the rig has no jawOpen"), "{e}");
}

#[test]
fn broken_plugins_are_refused_with_a_reason() {
    let dir = scratch("broken");
    let base = readme_c_example();
    let missing = dir.join("libnothere.so");
    let e = Plugin::load(&missing).unwrap_err();
    assert!(
        matches!(e, Error::NotFound(_)) && e.to_string().contains("no such file"),
        "{e}"
    );
    let text = dir.join("notalib.so");
    std::fs::write(&text, "hello").unwrap();
    let e = Plugin::load(&text).unwrap_err();
    assert!(matches!(e, Error::Load(..)), "{e}");

    let cases: [(&str, String, &str); 5] = [
        (
            "nosym",
            variant(
                &base,
                "*ferncap_retarget_v1(uint32_t host_abi_version) {",
                "*ferncap_retarget_v0(uint32_t host_abi_version) {",
            ),
            "has no symbol ferncap_retarget_v1",
        ),
        (
            "v2",
            variant(&base, "FERNCAP_RETARGET_ABI_VERSION, sizeof", "2u, sizeof"),
            "ABI mismatch: the plugin speaks ABI version 2, this host version 1",
        ),
        (
            "refuses",
            variant(&base, "? &TABLE : NULL", "? NULL : &TABLE"),
            "returned null: the plugin does not serve ABI version 1",
        ),
        (
            "short",
            variant(
                &base,
                "sizeof(FerncapRetargetV1), \"mouth\"",
                "16, \"mouth\"",
            ),
            "the plugin's table is 16 bytes",
        ),
        (
            "nullfn",
            variant(&base, "last_error, destroy,", "last_error, NULL,"),
            "the table has no function destroy",
        ),
    ];
    for (name, src, want) in cases {
        let so = build_c(&dir, name, &src);
        let e = Plugin::load(&so).unwrap_err();
        assert!(e.to_string().contains(want), "{name}: {e}");
        assert!(
            e.to_string().contains(&format!("lib{name}.so")),
            "{name}: names the file: {e}"
        );
    }

    // per-frame misbehaviour of a C plugin
    let pose = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let src = names(&["jawOpen"]);
    let nan = build_c(
        &dir,
        "nan",
        &variant(
            &base,
            "out[0] = w[m->jaw];",
            "out[0] = w[m->jaw] / 0.0f - w[m->jaw] / 0.0f;",
        ),
    );
    let mut inst = Plugin::load(&nan).unwrap().instantiate("", &src).unwrap();
    let e = inst.process(&[0.5], &pose).unwrap_err();
    assert!(
        e.to_string()
            .contains("non-finite value NaN for target \"MouthOpen\""),
        "{e}"
    );
    let count = build_c(
        &dir,
        "count",
        &variant(&base, "    return 2;\n}", "    return 3;\n}"),
    );
    let mut inst = Plugin::load(&count).unwrap().instantiate("", &src).unwrap();
    let e = inst.process(&[0.5], &pose).unwrap_err();
    assert!(
        e.to_string().contains("wrote 3 values for 2 targets"),
        "{e}"
    );
    let fails = build_c(
        &dir,
        "fails",
        &variant(
            &base,
            "if (n_out < 2) return -1;",
            "if (n_out < 99) return -1;",
        ),
    );
    let mut inst = Plugin::load(&fails).unwrap().instantiate("", &src).unwrap();
    let e = inst.process(&[0.5], &pose).unwrap_err();
    assert!(
        e.to_string()
            .contains("process failed (code -1): output too small"),
        "{e}"
    );
    let dup = build_c(
        &dir,
        "dup",
        &variant(
            &base,
            "{\"MouthOpen\", \"Smile\"}",
            "{\"Smile\", \"Smile\"}",
        ),
    );
    let e = Plugin::load(&dup)
        .unwrap()
        .instantiate("", &src)
        .err()
        .unwrap();
    assert!(e.to_string().contains("\"Smile\" appears twice"), "{e}");
}
