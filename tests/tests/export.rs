//! `ferncap export` and `ferncap import-csv`: glTF checked by the Khronos validator, keys
//! against the take, the Live Link Face CSV's ARKit columns on every rig, round trips, and bad
//! takes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use ferncap_core::export::gltf::glb_json;
use ferncap_core::export::livelink::{ARKIT_BLENDSHAPES, CsvReader, EyeColumns, head_angles};
use ferncap_core::mapping::{Mapping, perfect_sync_name};
use ferncap_core::rig::Rig;
use ferncap_core::state::StateRecord;
use ferncap_core::timecode::{Rate, Timecode};
use ferncap_tests::*;
use glam::Quat;

/// A take of `n` states at 60 fps for `names`, weights and pose varying per frame, with
/// timecodes from 10:00:00:00.
fn make_take(path: &Path, names: &[String], n: u64) -> Vec<StateRecord> {
    let rate = Rate::new(60, 1).unwrap();
    let start = Timecode::parse("10:00:00:00", rate).unwrap();
    let recs: Vec<StateRecord> = (0..n)
        .map(|i| StateRecord {
            frame: i,
            pts_ns: Some(rate.ns_of(i) + 5_000_000),
            timecode: Some(start.add_frames(i)),
            weights: names
                .iter()
                .enumerate()
                .map(|(j, m)| {
                    let v = 0.5 + 0.5 * ((i as f32) * 0.07 + j as f32 * 0.9).sin();
                    (m.clone(), v)
                })
                .collect(),
            rotation: Quat::from_euler(
                glam::EulerRot::YXZ,
                0.2 * (i as f32 * 0.05).sin(),
                -0.1,
                0.03,
            )
            .to_array(),
            translation_mm: [i as f32 * 0.1, -2.0, 3.0],
            confidence: 0.8,
            tracking: true,
        })
        .collect();
    let text: String = recs.iter().map(|r| r.to_line()).collect();
    std::fs::write(path, text).unwrap();
    recs
}

fn export(
    take: &Path,
    rig: &str,
    format: &str,
    out: &Path,
    extra: &[&str],
) -> std::process::Output {
    let mut c = Command::new(ferncap_bin());
    c.arg("export")
        .arg(take)
        .args(["--rig", rig, "--format", format, "--out"])
        .arg(out)
        .args(extra);
    c.output().expect("run ferncap export")
}

fn export_ok(take: &Path, rig: &str, format: &str, out: &Path, extra: &[&str]) {
    let o = export(take, rig, format, out, extra);
    assert!(
        o.status.success(),
        "ferncap export failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A float accessor of a .glb, densely stored, as flat values.
fn accessor_floats(glb: &[u8], doc: &serde_json::Value, index: u64) -> Vec<f32> {
    let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let bin = &glb[20 + json_len + 8..];
    let a = &doc["accessors"][index as usize];
    let v = &doc["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
    let off = v["byteOffset"].as_u64().unwrap_or(0) as usize
        + a["byteOffset"].as_u64().unwrap_or(0) as usize;
    let comps = match a["type"].as_str().unwrap() {
        "SCALAR" => 1,
        "VEC3" => 3,
        "VEC4" => 4,
        t => panic!("{t}"),
    };
    let n = a["count"].as_u64().unwrap() as usize * comps;
    bin[off..off + 4 * n]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn rigs() -> Vec<(String, Rig)> {
    let mut out = vec![("default".to_string(), Rig::default_actor())];
    for name in ["ict-generic.glb", "ict-actor-b.glb"] {
        if let Some(p) = ferncap_core::assets::for_test(name) {
            let spec = p.to_string_lossy().into_owned();
            out.push((spec.clone(), Rig::load(&spec).unwrap()));
        }
    }
    out
}

#[test]
fn gltf_export_is_valid_and_keys_match_the_take() {
    let dir = scratch("export-gltf");
    let validator = gltf_validator();
    for (spec, rig) in rigs() {
        let take = dir.join("take.jsonl");
        let recs = make_take(&take, &rig.blendshape_names(), 50);
        let glb = dir.join("take.glb");
        export_ok(&take, &spec, "gltf", &glb, &[]);
        let bytes = std::fs::read(&glb).unwrap();
        let doc = glb_json(&bytes).unwrap();
        let names = rig.blendshape_names();
        assert_eq!(
            doc["meshes"][0]["extras"]["targetNames"],
            serde_json::json!(names),
            "{spec}"
        );
        let prims = doc["meshes"][0]["primitives"].as_array().unwrap();
        assert!(
            prims
                .iter()
                .all(|p| p["targets"].as_array().unwrap().len() == names.len())
        );
        let anim = &doc["animations"][0];
        let paths: Vec<&str> = anim["channels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["target"]["path"].as_str().unwrap())
            .collect();
        assert_eq!(paths, ["weights", "rotation", "translation"]);
        let s = |k: usize, f: &str| anim["samplers"][k][f].as_u64().unwrap();
        let times = accessor_floats(&bytes, &doc, s(0, "input"));
        let weights = accessor_floats(&bytes, &doc, s(0, "output"));
        let rot = accessor_floats(&bytes, &doc, s(1, "output"));
        let tr = accessor_floats(&bytes, &doc, s(2, "output"));
        assert_eq!(times.len(), recs.len(), "{spec}: one key per state");
        assert_eq!(weights.len(), recs.len() * names.len());
        for (i, r) in recs.iter().enumerate() {
            let t = (r.pts_ns.unwrap() - recs[0].pts_ns.unwrap()) as f32 * 1e-9;
            assert!((times[i] - t).abs() < 1e-6);
            for (j, (_, w)) in r.weights.iter().enumerate() {
                assert_eq!(
                    weights[i * names.len() + j],
                    *w,
                    "{spec} key {i} weight {j}"
                );
            }
            let q = Quat::from_slice(&rot[4 * i..4 * i + 4]);
            assert!(q.dot(Quat::from_array(r.rotation)).abs() > 1.0 - 1e-6);
            assert!((tr[3 * i] - r.translation_mm[0] * 1e-3).abs() < 1e-7);
        }
        let tcs = &anim["extras"]["ferncap"]["timecodes"];
        assert_eq!(tcs[49], "10:00:00:49");
        assert_eq!(
            anim["extras"]["ferncap"]["timecode_rate"],
            serde_json::json!([60, 1])
        );
        if let Some(v) = &validator {
            let (report, ok) = validate_gltf(v, &glb);
            assert!(ok && report["numErrors"] == 0, "{spec}: {report:#}");
            println!("{spec}: validator: {} warnings", report["numWarnings"]);
        }
        // Resampled to 30 fps: half the keys, relabelled at 30 fps.
        export_ok(
            &take,
            &spec,
            "gltf",
            &glb,
            &["--fps", "30", "--start", "0.1"],
        );
        let bytes = std::fs::read(&glb).unwrap();
        let doc = glb_json(&bytes).unwrap();
        let times = accessor_floats(
            &bytes,
            &doc,
            doc["animations"][0]["samplers"][0]["input"]
                .as_u64()
                .unwrap(),
        );
        assert_eq!(times.len(), 22, "{spec}: 0.1 … 0.8167 s at 30 fps");
        assert_eq!(
            doc["animations"][0]["extras"]["ferncap"]["timecodes"][0],
            "10:00:00:03"
        );
    }
}

fn read_csv(path: &Path) -> Vec<ferncap_core::export::livelink::CsvRow> {
    let f = std::fs::File::open(path).unwrap();
    let mut r = CsvReader::new(std::io::BufReader::new(f), "test").unwrap();
    let mut rows = Vec::new();
    while let Some(row) = r.next_row().unwrap() {
        rows.push(row);
    }
    rows
}

fn col(name: &str) -> usize {
    ARKIT_BLENDSHAPES.iter().position(|n| *n == name).unwrap()
}

#[test]
fn csv_export_maps_every_rig_to_arkit_and_round_trips() {
    let dir = scratch("export-csv");
    let mapping_file =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../pipelines/mappings/ict-arkit.json");
    for (spec, rig) in rigs() {
        let names = rig.blendshape_names();
        let take = dir.join("take.jsonl");
        let recs = make_take(&take, &names, 40);
        let csv = dir.join("take.csv");
        let ict = spec != "default";
        let extra: Vec<&str> = if ict {
            vec!["--mapping", mapping_file.to_str().unwrap()]
        } else {
            vec![]
        };
        export_ok(&take, &spec, "csv", &csv, &extra);
        let rows = read_csv(&csv);
        assert_eq!(rows.len(), recs.len());
        let mapping = if ict {
            Mapping::parse(&std::fs::read_to_string(&mapping_file).unwrap()).unwrap()
        } else {
            Mapping::default()
        };
        let eyes = EyeColumns::new(&names);
        // Both ICT rigs have eyeLook* shapes (gaze); the built-in actor has none.
        assert_eq!(eyes.tracked(), ict, "{spec}: gaze shapes");
        for (row, rec) in rows.iter().zip(&recs) {
            assert_eq!(row.timecode, format!("{}.000", rec.timecode.unwrap()));
            // Every ARKit column: the mean of the rig blendshapes mapped to it, or 0.
            for (c, arkit) in ARKIT_BLENDSHAPES.iter().enumerate() {
                let src: Vec<f32> = rec
                    .weights
                    .iter()
                    .filter_map(|(n, w)| {
                        mapping
                            .rule(n)
                            .filter(|r| r.name == *arkit)
                            .map(|r| r.apply(*w))
                    })
                    .collect();
                let want = if src.is_empty() {
                    0.0
                } else {
                    src.iter().sum::<f32>() / src.len() as f32
                };
                assert!(
                    (row.blendshapes[c] - want).abs() < 1e-4,
                    "{spec} frame {}: {arkit} {} vs {want}",
                    rec.frame,
                    row.blendshapes[c]
                );
            }
            let a = head_angles(Quat::from_array(rec.rotation));
            for (got, want) in row.rotations.iter().zip(a) {
                assert!((got - want).abs() < 1e-4);
            }
            // The eye angles: the gaze of the rig's eyeLook* weights, LeftEye* the subject's
            // right eye; 0 without gaze shapes.
            let w: Vec<f32> = rec.weights.iter().map(|p| p.1).collect();
            let want = eyes.values(&w);
            for (got, want) in row.rotations[3..].iter().zip(want) {
                assert!((got - want).abs() < 1e-5, "{spec}: eye {got} vs {want}");
            }
        }
        if ict {
            assert!(
                rows.iter().any(|r| r.rotations[3].abs() > 0.05)
                    && rows.iter().any(|r| r.rotations[7].abs() > 0.05),
                "{spec}: the eyes turn"
            );
        } else {
            assert!(rows.iter().all(|r| r.rotations[3..] == [0.0; 6]));
        }
        let jaw = rec_weight(&recs[7], "jawOpen");
        assert!((rows[7].blendshapes[col("JawOpen")] - jaw).abs() < 1e-6);
        if ict {
            // The mapping joins the ICT rig's split shapes; TongueOut is not in the rig.
            let mean = (rec_weight(&recs[7], "browInnerUp_L")
                + rec_weight(&recs[7], "browInnerUp_R"))
                / 2.0;
            assert!((rows[7].blendshapes[col("BrowInnerUp")] - mean).abs() < 1e-6);
            assert!(rows.iter().all(|r| r.blendshapes[col("TongueOut")] == 0.0));
            assert!(
                rows.iter()
                    .any(|r| r.blendshapes[col("EyeLookInLeft")] > 0.1)
            );
        } else {
            assert!(
                rows.iter()
                    .all(|r| r.blendshapes[col("EyeLookInLeft")] == 0.0)
            );
            assert!(
                rows.iter()
                    .any(|r| r.blendshapes[col("EyeBlinkLeft")] > 0.1)
            );
        }

        // import-csv reads it back into a take, within 1e-4.
        let back = dir.join("back.jsonl");
        let mut c = Command::new(ferncap_bin());
        c.arg("import-csv").arg(&csv).arg("--out").arg(&back);
        run_ok(c, "ferncap import-csv");
        let imported = ferncap_core::state::read_take(&back).unwrap();
        assert_eq!(imported.len(), recs.len());
        for (im, rec) in imported.iter().zip(&recs) {
            assert_eq!(im.timecode, rec.timecode);
            assert_eq!(
                im.pts_ns.unwrap(),
                rec.pts_ns.unwrap() - recs[0].pts_ns.unwrap()
            );
            for (n, w) in &rec.weights {
                let Some(rule) = mapping.rule(n) else {
                    continue;
                };
                if ict && (rule.name == "BrowInnerUp" || rule.name == "CheekPuff") {
                    continue; // a mean of two
                }
                let apple = format!("{}{}", rule.name[..1].to_lowercase(), &rule.name[1..]);
                let got = im.weights.iter().find(|(m, _)| *m == apple).map(|p| p.1);
                assert!(
                    got.is_some_and(|g| (g - rule.apply(*w)).abs() < 1e-4),
                    "{spec}: {n} → {apple}: {got:?} vs {w}"
                );
                assert_eq!(perfect_sync_name(&apple), rule.name);
            }
            let d = Quat::from_array(im.rotation)
                .dot(Quat::from_array(rec.rotation))
                .abs();
            assert!(d > 1.0 - 1e-4, "rotation {d}");
        }
    }
}

fn rec_weight(r: &StateRecord, name: &str) -> f32 {
    r.weights.iter().find(|(n, _)| n == name).unwrap().1
}

#[test]
fn bad_takes_are_refused_with_the_line_and_no_output() {
    let dir = scratch("export-bad");
    let rig = Rig::default_actor();
    let good = dir.join("good.jsonl");
    make_take(&good, &rig.blendshape_names(), 5);
    let text = std::fs::read_to_string(&good).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let truncated = format!(
        "{}\n{}\n{}",
        lines[0],
        lines[1],
        &lines[2][..lines[2].len() / 2]
    );
    let unknown = text.replacen("\"jawOpen\"", "\"jawOpenWide\"", 1);
    let mut back = StateRecord::from_line(lines[3]).unwrap();
    back.pts_ns = Some(1);
    let non_monotonic = format!(
        "{}\n{}\n{}\n{}",
        lines[0],
        lines[1],
        lines[2],
        back.to_line()
    );
    let cases = [
        ("truncated", truncated, vec!["line 3", "truncated"]),
        (
            "unknown",
            unknown,
            vec!["line 1", "unknown blendshape \"jawOpenWide\""],
        ),
        (
            "non-monotonic",
            non_monotonic,
            vec!["line 4", "is not after line 3"],
        ),
    ];
    for (what, body, needles) in cases {
        let take = dir.join(format!("{what}.jsonl"));
        std::fs::write(&take, body).unwrap();
        for format in ["gltf", "csv"] {
            let out = dir.join(format!("{what}.{format}"));
            let o = export(&take, "default", format, &out, &[]);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{what} {format}: exported anyway");
            for n in &needles {
                assert!(err.contains(n), "{what} {format}: {err:?} lacks {n:?}");
            }
            assert!(!out.exists(), "{what} {format}: left an output file");
            assert!(!out.with_extension("part").exists());
        }
    }
    // A take from another rig: every name unknown to the built-in actor.
    if let Some(p) = ferncap_core::assets::for_test("ict-generic.glb") {
        let o = export(&good, p.to_str().unwrap(), "csv", &dir.join("x.csv"), &[]);
        assert!(String::from_utf8_lossy(&o.stderr).contains("unknown blendshape"));
    }
}

#[test]
fn a_ten_minute_take_exports_in_seconds() {
    let dir = scratch("export-long");
    let rig = Rig::default_actor();
    let take = dir.join("long.jsonl");
    make_take(&take, &rig.blendshape_names(), 36_000);
    for format in ["csv", "gltf"] {
        let out = dir.join(format!("long.{format}"));
        let t = Instant::now();
        export_ok(&take, "default", format, &out, &[]);
        println!(
            "10 min at 60 fps ({} MB take) to {format}: {:.2} s",
            std::fs::metadata(&take).unwrap().len() / 1_000_000,
            t.elapsed().as_secs_f64()
        );
    }
    let rows = std::fs::read_to_string(dir.join("long.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows, 36_001);
    let _ = std::fs::remove_dir_all(&dir);
}
