//! Scoring footage against a truth (`ferncap performance export`, `ferncap render
//! --performance`, `ferncap eval --frames … --truth …`), rigrender's render options, and the
//! robustness suite (`ferncap experiment robustness`), through the built `ferncap` and
//! plugin.

use std::path::Path;

use ferncap_tests::*;

const FRAMES: &str = "24";

fn ferncap(args: &[&str], what: &str) -> String {
    let mut c = gst_command(ferncap_bin().to_str().unwrap());
    c.args(args);
    String::from_utf8_lossy(&run_ok(c, what).stdout).into_owned()
}

fn ferncap_fails(args: &[&str]) -> String {
    let mut c = gst_command(ferncap_bin().to_str().unwrap());
    c.args(args);
    let out = c.output().expect("run ferncap");
    assert!(!out.status.success(), "ferncap {args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// An eval report without what legitimately differs between runs: the name, the timing.
fn scores(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("performance");
    o.remove("track_ms");
    v
}

#[test]
fn footage_through_files_scores_as_the_rendered_performance() {
    let _g = heavy();
    let model = small_model();
    let m = model.to_str().unwrap();
    let dir = scratch("footage");
    let p = |n: &str| dir.join(n).display().to_string();
    // the rendered path
    ferncap(
        &[
            "eval",
            "--model",
            m,
            "--performance",
            "seed=3",
            "--frames",
            FRAMES,
            "--json",
            &p("rendered.json"),
            "--brief",
        ],
        "ferncap eval (rendered)",
    );
    // the truth, and ferncap's renders of it as files: stacked, per view, recorded
    ferncap(
        &[
            "performance",
            "export",
            "seed=3",
            "--model",
            m,
            "--frames",
            FRAMES,
            "--out",
            &p("truth.jsonl"),
        ],
        "ferncap performance export",
    );
    let truth = std::fs::read_to_string(dir.join("truth.jsonl")).unwrap();
    assert_eq!(truth.lines().count(), 24);
    assert!(
        truth
            .lines()
            .all(|l| l.contains("\"pts_ns\"") && l.contains("\"tracking\":true"))
    );
    ferncap(
        &[
            "render",
            "--performance",
            "seed=3",
            "--model",
            m,
            "--frames",
            FRAMES,
            "--out-dir",
            &p("stacked"),
        ],
        "ferncap render --performance",
    );
    ferncap(
        &[
            "render",
            "--performance",
            "seed=3",
            "--model",
            m,
            "--frames",
            FRAMES,
            "--per-view",
            "--out-dir",
            &p("views"),
        ],
        "ferncap render --performance --per-view",
    );
    assert!(dir.join("stacked/000023.png").is_file() && dir.join("views/000023_1.png").is_file());
    assert_eq!(
        std::fs::read_to_string(dir.join("stacked/truth.jsonl")).unwrap(),
        truth,
        "render writes the same truth"
    );
    gst_launch(&format!(
        "rigrender performance=seed=3 frames={FRAMES} ! avenc_ffv1 ! matroskamux ! filesink location={}",
        p("take.mkv")
    ));
    let rendered = scores(&dir.join("rendered.json"));
    for footage in ["stacked", "views", "take.mkv"] {
        let json = p(&format!("{footage}.json"));
        let out = ferncap(
            &[
                "eval",
                "--model",
                m,
                "--frames",
                &p(footage),
                "--truth",
                &p("truth.jsonl"),
                "--json",
                &json,
                "--brief",
            ],
            &format!("ferncap eval --frames {footage}"),
        );
        assert!(out.contains("Spearman"), "{out}");
        assert_eq!(
            scores(Path::new(&json)),
            rendered,
            "{footage} scores as rendered"
        );
    }
    let r = &rendered;
    assert!(r["confidence"]["mean"].as_f64().unwrap() > 0.0);
    assert!(r["confidence"]["spearman_error"].as_f64().is_some());
    // footage and truth must match, frame for frame
    let short: String = truth.lines().take(20).map(|l| format!("{l}\n")).collect();
    std::fs::write(dir.join("short.jsonl"), short).unwrap();
    let e = ferncap_fails(&[
        "eval",
        "--model",
        m,
        "--frames",
        &p("take.mkv"),
        "--truth",
        &p("short.jsonl"),
    ]);
    assert!(e.contains("more frames than the truth's 20"), "{e}");
    let e = ferncap_fails(&[
        "eval",
        "--model",
        m,
        "--frames",
        &p("stacked"),
        "--truth",
        &p("short.jsonl"),
    ]);
    assert!(e.contains("24 frames against a truth of 20"), "{e}");
    let e = ferncap_fails(&["eval", "--model", m, "--frames", &p("stacked")]);
    assert!(e.contains("--truth"), "{e}");
    std::fs::remove_file(dir.join("stacked/000007.png")).unwrap();
    let e = ferncap_fails(&[
        "eval",
        "--model",
        m,
        "--frames",
        &p("stacked"),
        "--truth",
        &p("truth.jsonl"),
    ]);
    assert!(e.contains("frame 7 is missing"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rigrender_renders_with_its_render_options() {
    let _g = heavy();
    let dir = scratch("render-options");
    let png = |opts: &str, name: &str| {
        let out = dir.join(name);
        gst_launch(&format!(
            "rigrender weights=jawOpen=0.5 num-buffers=1 {opts} ! videoconvert ! pngenc ! filesink location={}",
            out.display()
        ));
        std::fs::read(out).unwrap()
    };
    let plain = png("", "plain.png");
    let jpeg = png("render-options=jpeg=30,occluder=hand", "options.png");
    assert_ne!(plain, jpeg);
    // a bad option is an error naming it, at start
    let mut c = gst_command("gst-launch-1.0");
    c.args([
        "-q",
        "rigrender",
        "weights=jawOpen=0.5",
        "num-buffers=1",
        "render-options=shiny=1",
        "!",
        "fakesink",
    ]);
    let out = c.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("shiny"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_robustness_suite_reports_every_perturbation_against_the_clean_run() {
    let _g = heavy();
    let model = small_model();
    let dir = scratch("robustness");
    let out = ferncap(
        &[
            "experiment",
            "robustness",
            "--model",
            model.to_str().unwrap(),
            "--frames",
            "12",
            "--only",
            "jpeg,occlusion,calibration",
            "--out-dir",
            dir.to_str().unwrap(),
        ],
        "ferncap experiment robustness",
    );
    assert!(out.contains("| jpeg | quality 80 |"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("robustness.json")).unwrap())
            .unwrap();
    let rows = v[0]["rows"].as_array().unwrap();
    let names: Vec<&str> = rows
        .iter()
        .map(|r| r["perturbation"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "clean",
            "jpeg",
            "jpeg",
            "jpeg",
            "occlusion",
            "occlusion",
            "occlusion",
            "calibration",
            "calibration"
        ]
    );
    assert_eq!(rows[0]["mean_ratio"].as_f64(), Some(1.0));
    for r in rows {
        let mean = r["mean_mm"].as_f64().unwrap();
        let clean = rows[0]["mean_mm"].as_f64().unwrap();
        assert!((r["mean_ratio"].as_f64().unwrap() - mean / clean).abs() < 1e-3);
        // the streamed error is the filtered report's, against the clean run's
        let streamed = r["streamed_mm"].as_f64().unwrap();
        assert_eq!(Some(streamed), r["report"]["filtered"]["mean_mm"].as_f64());
        let clean_streamed = rows[0]["streamed_mm"].as_f64().unwrap();
        assert!((r["streamed_ratio"].as_f64().unwrap() - streamed / clean_streamed).abs() < 1e-3);
        assert_eq!(r["report"]["frames"].as_u64(), Some(12));
        let c = r["confidence"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&c));
    }
    for r in &rows[4..7] {
        assert!(r["measured"].as_str().unwrap().contains("hides"), "{r}");
    }
    // calibration rows are tracked again with the cameras refined from neutral frames
    for r in &rows[7..] {
        let x = &r["refined"];
        assert!(x["mean_mm"].as_f64().unwrap() > 0.0, "{r}");
        assert_eq!(x["corrections"].as_array().map(Vec::len), Some(2), "{r}");
    }
    assert!(rows[..7].iter().all(|r| r.get("refined").is_none()));
    assert!(
        out.contains("camera 0 yaw 0.5°: cameras refined from 30 neutral frames"),
        "{out}"
    );
    assert!(dir.join("robustness.md").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}
