//! Fuzz-style tests of every loader (issue 10): thousands of seeded mutants of valid files per
//! loader, each of which must load or give a clear error: no panic, no abort, bounded time
//! and memory. Loaders: model files, glTF (`.gltf` and `.glb`, with external buffers and
//! textures), camera-rig JSON (with a `calibration` reference), OpenCV YAML and JSON, light
//! probes (`.hdr`, `.exr`), blendshape mapping files, state lines and take files.
//!
//! Each loader gets `FERNCAP_FUZZ_ITERATIONS` mutants (default 3000; CI runs the default).
//! A failure prints the loader, the iteration and the mutant, reproducible from the seed.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::Write;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::time::Instant;

use ferncap_core::camera::{CameraRig, parse_opencv};
use ferncap_core::regress::{TrainSettings, model_file};
use ferncap_core::render::Environment;
use ferncap_core::rig::{Rig, gltf_import};
use ferncap_core::state::{StateRecord, read_take};
use ferncap_core::test_support::{basic_design, train_small};
use ferncap_tests::mutate::{Mutator, TEXT_TOKENS};
use serde_json::json;

// ---------------------------------------------------------------------------------------------
// Memory accounting: the bytes allocated and not yet freed by this thread, and their peak.
// ---------------------------------------------------------------------------------------------

struct Counting;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn account(delta: isize) {
    let _ = LIVE.try_with(|l| {
        let v = l.get() + delta;
        l.set(v);
        let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        account(layout.size() as isize);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        account(layout.size() as isize);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        account(-(layout.size() as isize));
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new: usize) -> *mut u8 {
        account(new as isize - layout.size() as isize);
        unsafe { System.realloc(ptr, layout, new) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// The most one input may make a loader allocate at once (the largest seed needs a few MB).
const MAX_PEAK_BYTES: isize = 256 << 20;
/// The longest one input may take (on a loaded 2-core CI machine).
const MAX_SECONDS: f64 = 5.0;

fn iterations() -> usize {
    std::env::var("FERNCAP_FUZZ_ITERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3000)
}

fn panic_message(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<String>()
        .cloned()
        .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_default()
}

fn show(input: &[u8]) -> String {
    let head: String = String::from_utf8_lossy(&input[..input.len().min(300)]).into_owned();
    format!("{} bytes: {head:?}", input.len())
}

/// Feeds `n` mutants of the seeds to `load`; every one must return without a panic, in
/// bounded time and memory, and an error must have a message. Mutants are sometimes mutated
/// again, to get further from the seeds. Returns (loaded, refused).
fn fuzz(
    name: &str,
    seed: u64,
    seeds: &[Vec<u8>],
    tokens: &[&str],
    fix: impl Fn(Vec<u8>) -> Vec<u8>,
    load: impl Fn(&[u8]) -> Result<(), String>,
) -> (usize, usize) {
    fuzz_with(name, seed, seeds, tokens, |m, b| m.mutate(b), fix, load)
}

/// A JSON format: half the mutants are structure-aware ([`Mutator::mutate_json`]).
fn json_mutant(m: &mut Mutator, b: &[u8]) -> Vec<u8> {
    if m.below(2) == 0 {
        m.mutate_json(b)
    } else {
        m.mutate(b)
    }
}

/// [`fuzz`] with a choice of mutation.
fn fuzz_with(
    name: &str,
    seed: u64,
    seeds: &[Vec<u8>],
    tokens: &[&str],
    mutate: impl Fn(&mut Mutator, &[u8]) -> Vec<u8>,
    fix: impl Fn(Vec<u8>) -> Vec<u8>,
    load: impl Fn(&[u8]) -> Result<(), String>,
) -> (usize, usize) {
    let mut m = Mutator::new(seed, tokens);
    let (mut ok, mut refused) = (0, 0);
    let mut last: Option<Vec<u8>> = None;
    let t_all = Instant::now();
    for i in 0..iterations() {
        let base = match &last {
            Some(l) if m.below(3) == 0 => l.clone(),
            _ => seeds[m.below(seeds.len())].clone(),
        };
        let input = fix(mutate(&mut m, &base));
        PEAK.with(|p| p.set(LIVE.with(Cell::get)));
        let start = LIVE.with(Cell::get);
        let t0 = Instant::now();
        let r = std::panic::catch_unwind(AssertUnwindSafe(|| load(&input)));
        let secs = t0.elapsed().as_secs_f64();
        let peak = PEAK.with(Cell::get) - start;
        match r {
            Err(e) => panic!(
                "{name} #{i} panicked: {}\n  input {}",
                panic_message(&*e),
                show(&input)
            ),
            Ok(Ok(())) => ok += 1,
            Ok(Err(msg)) => {
                assert!(
                    !msg.trim().is_empty(),
                    "{name} #{i}: an empty error\n  input {}",
                    show(&input)
                );
                refused += 1;
            }
        }
        assert!(
            secs < MAX_SECONDS,
            "{name} #{i} took {secs:.1} s\n  input {}",
            show(&input)
        );
        assert!(
            peak < MAX_PEAK_BYTES,
            "{name} #{i} allocated {} MB at once\n  input {}",
            peak >> 20,
            show(&input)
        );
        last = Some(input);
    }
    println!(
        "{name}: {} mutants in {:.1} s: {ok} loaded, {refused} refused",
        iterations(),
        t_all.elapsed().as_secs_f64()
    );
    assert!(
        refused > 0,
        "{name}: no mutant was refused: the fuzzer is not biting"
    );
    (ok, refused)
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ferncap-fuzz-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::File::create(&p).unwrap().write_all(bytes).unwrap();
    p
}

// ---------------------------------------------------------------------------------------------
// Model files
// ---------------------------------------------------------------------------------------------

/// The header fields rebuilt around a mutated payload (nine mutants in ten), so that
/// mutations reach the decoder and the validation instead of stopping at the checksum.
fn fix_header(mut b: Vec<u8>) -> Vec<u8> {
    if b.len() < 28 || &b[..8] != model_file::MAGIC || crc32fast::hash(&b).is_multiple_of(10) {
        return b;
    }
    let payload = b[28..].to_vec();
    b[16..24].copy_from_slice(&(payload.len() as u64).to_le_bytes());
    b[24..28].copy_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    b
}

#[test]
fn model_files() {
    let rig = Rig::default_actor();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let settings = TrainSettings {
        stages: 2,
        ferns: 3,
        depth: 3,
        points: 24,
        metric_points: 12,
        ..TrainSettings::default()
    };
    let (_, model) = train_small(&rig, &cams, &basic_design(0), &settings).unwrap();
    let bytes = model_file::to_bytes(&model).unwrap();
    assert!(model_file::from_bytes(&bytes, "seed").is_ok());
    // Mutants of a small model; the header is rebuilt around most of them.
    let (ok, _) = fuzz(
        "model",
        1,
        &[bytes],
        &[],
        fix_header,
        |b| match model_file::from_bytes(b, "fuzz.ferns") {
            Ok(m) => {
                // what loads is usable: the tracker's tables can be built
                ferncap_core::regress::runtime::FastModel::new(&m);
                Ok(())
            }
            Err(e) => Err(e.to_string()),
        },
    );
    println!("model: {ok} mutants still loaded (changed numbers in range)");
}

// ---------------------------------------------------------------------------------------------
// glTF
// ---------------------------------------------------------------------------------------------

fn le(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|f| f.to_le_bytes()).collect()
}

/// A quad with a morph target and a textured material: the binary buffer and the JSON
/// (buffer `uri` as given; none for a GLB).
fn quad(uri: Option<&str>, texture: serde_json::Value) -> (Vec<u8>, serde_json::Value) {
    let pos = le(&[
        -0.05, -0.05, 0.1, 0.05, -0.05, 0.1, 0.05, 0.05, 0.1, -0.05, 0.05, 0.1,
    ]);
    let uv = le(&[0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
    let idx: Vec<u8> = [0u16, 1, 2, 0, 2, 3, 0, 0]
        .iter()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let target = le(&[
        0.0, -0.01, 0.0, 0.0, -0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ]);
    let region = le(&[1.0, 1.0, 1.0, 1.0]);
    let mut bin = Vec::new();
    let mut views = Vec::new();
    for part in [&pos, &uv, &idx, &target, &region] {
        views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": part.len()}));
        bin.extend_from_slice(part);
    }
    let mut buffer = json!({"byteLength": bin.len()});
    if let Some(u) = uri {
        buffer["uri"] = json!(u);
    }
    let doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "buffers": [buffer],
        "bufferViews": views,
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [-0.05, -0.05, 0.1], "max": [0.05, 0.05, 0.1]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"},
            {"bufferView": 3, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 4, "componentType": 5126, "count": 4, "type": "SCALAR"},
        ],
        "images": [texture],
        "textures": [{"source": 0}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "meshes": [{
            "primitives": [{
                "attributes": {"POSITION": 0, "TEXCOORD_0": 1, "_SAMPLE_REGION": 4},
                "indices": 2,
                "material": 0,
                "targets": [{"POSITION": 3}],
            }],
            "extras": {"targetNames": ["jawOpen"]},
        }],
    });
    (bin, doc)
}

fn glb(doc: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut j = serde_json::to_vec(doc).unwrap();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let total = 12 + 8 + j.len() + 8 + bin.len();
    let mut out = b"glTF".to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(bin);
    out
}

fn png() -> Vec<u8> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(&[200u8; 2 * 2 * 4], 2, 2, image::ExtendedColorType::Rgba8)
        .unwrap();
    out
}

#[test]
fn gltf_rigs() {
    let dir = scratch("gltf");
    let (bin, _) = quad(None, json!({}));
    write(&dir, "quad.bin", &bin);
    write(&dir, "tex.png", &png());
    let external = json!({"uri": "tex.png"});
    let (_, doc_ext) = quad(Some("quad.bin"), external.clone());
    let (_, doc_glb) = quad(None, external);
    let gltf = serde_json::to_vec_pretty(&doc_ext).unwrap();
    let glb = glb(&doc_glb, &bin);
    for seed in [&gltf, &glb] {
        gltf_import::import_bytes(seed, "seed.gltf", Some(&dir)).expect("the seeds import");
    }
    let tokens = [
        TEXT_TOKENS,
        &[
            "\"../quad.bin\"",
            "\"/etc/hostname\"",
            "\"file:quad.bin\"",
            "\"quad.bin\"",
            "\"tex.png\"",
            "\"count\": 100000000",
            "\"byteLength\": 4294967295",
            "\"byteStride\": 255",
            "\"sparse\": {\"count\": 2, \"indices\": {\"bufferView\": 2, \"componentType\": 5125}, \"values\": {\"bufferView\": 0}}",
            "\"nodes\": [{\"mesh\": 0, \"children\": [0]}]",
            "\"matrix\": [1e30,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]",
            "\"scale\": [1e38, 1e38, 1e38]",
            "5125",
            "5121",
            "\"MAT4\"",
        ],
    ]
    .concat();
    fuzz_with(
        "glTF",
        2,
        &[gltf, glb],
        &tokens,
        |m, b| {
            // a GLB: its JSON chunk mutated as JSON half the time, the container kept
            if b.starts_with(b"glTF") && b.len() > 20 && m.below(2) == 0 {
                let jlen = u32::from_le_bytes([b[12], b[13], b[14], b[15]]) as usize;
                if let Some(j) = b.get(20..20 + jlen) {
                    let rest = &b[20 + jlen..];
                    if let Ok(doc) = serde_json::from_slice(&m.mutate_json(j))
                        && rest.len() > 8
                    {
                        return self::glb(&doc, &rest[8..]);
                    }
                }
            }
            json_mutant(m, b)
        },
        |b| b,
        |b| {
            gltf_import::import_bytes(b, "fuzz.gltf", Some(&dir))
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
}

// ---------------------------------------------------------------------------------------------
// Cameras: camera-rig JSON and OpenCV FileStorage
// ---------------------------------------------------------------------------------------------

const YAML: &str = "%YAML:1.0
---
camera_name: left
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.1, 0.01, 0., 0., 0. ]
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
T: [ 30., 0., 0. ]
";

const JSON_CALIBRATION: &str = r#"{"camera_name": "right", "image_width": 640, "image_height": 480,
 "camera_matrix": {"type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d",
   "data": [500.0, 0.0, 319.5, 0.0, 500.0, 239.5, 0.0, 0.0, 1.0]},
 "distortion_coefficients": {"type_id": "opencv-matrix", "rows": 1, "cols": 5, "dt": "d",
   "data": [0.0, 0.0, 0.0, 0.0, 0.0]},
 "rvec": [0.0, 0.1, 0.0], "tvec": [-30.0, 0.0, 0.0]}"#;

const YAML_TOKENS: &[&str] = &[
    "&a [1, 2, 3]",
    "*a",
    "&b",
    "!!opencv-matrix",
    "rows: 100000",
    "cols: 0",
    "data: [",
    "image_width: 16384",
    "image_height: 4294967295",
    "? ",
    "|\n  ",
    ">",
    "{a: [b, {c: d}]}",
];

#[test]
fn opencv_calibrations() {
    assert!(parse_opencv(YAML, "seed.yml").is_ok());
    assert!(parse_opencv(JSON_CALIBRATION, "seed.json").is_ok());
    let tokens = [TEXT_TOKENS, YAML_TOKENS].concat();
    fuzz_with(
        "OpenCV YAML/JSON",
        3,
        &[
            YAML.as_bytes().to_vec(),
            JSON_CALIBRATION.as_bytes().to_vec(),
        ],
        &tokens,
        json_mutant,
        |b| b,
        |b| {
            let text = String::from_utf8_lossy(b);
            parse_opencv(&text, "fuzz.yml")
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
}

#[test]
fn camera_rig_json() {
    let dir = scratch("rig");
    write(&dir, "left.yml", YAML.as_bytes());
    write(&dir, "right.json", JSON_CALIBRATION.as_bytes());
    let preset = CameraRig::load("helmet-wide", glam::Vec3::ZERO)
        .unwrap()
        .to_json();
    let mut v: serde_json::Value = serde_json::from_str(&preset).unwrap();
    for (cam, file) in v["cameras"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .zip(["left.yml", "right.json"])
    {
        let o = cam.as_object_mut().unwrap();
        for k in ["width", "height", "fx", "fy", "cx", "cy", "distortion"] {
            o.remove(k);
        }
        o.insert("calibration".into(), file.into());
    }
    let with_files = serde_json::to_string_pretty(&v).unwrap();
    for seed in [&preset, &with_files] {
        CameraRig::from_json(seed, "seed.json", Some(&dir)).expect("the seeds load");
    }
    let tokens = [
        TEXT_TOKENS,
        &[
            "\"calibration\": \"../left.yml\"",
            "\"calibration\": \"/dev/zero\"",
            "\"calibration\": \"left.yml\"",
            "\"width\": 16384",
            "\"height\": 1e9",
        ],
    ]
    .concat();
    fuzz_with(
        "camera-rig JSON",
        4,
        &[preset.into_bytes(), with_files.into_bytes()],
        &tokens,
        json_mutant,
        |b| b,
        |b| {
            CameraRig::from_json(&String::from_utf8_lossy(b), "fuzz.json", Some(&dir))
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
}

// ---------------------------------------------------------------------------------------------
// Light probes
// ---------------------------------------------------------------------------------------------

#[test]
fn light_probes() {
    use image::ImageEncoder;
    let (w, h) = (32u32, 16u32);
    let rgb: Vec<f32> = (0..w * h)
        .flat_map(|i| {
            let v = 0.2 + (i % w) as f32 / w as f32;
            [v, v * 0.9, v * 0.8]
        })
        .collect();
    let mut hdr = Vec::new();
    image::codecs::hdr::HdrEncoder::new(&mut hdr)
        .encode(
            &rgb.chunks(3)
                .map(|c| image::Rgb([c[0], c[1], c[2]]))
                .collect::<Vec<_>>(),
            w as usize,
            h as usize,
        )
        .unwrap();
    let mut exr = std::io::Cursor::new(Vec::new());
    image::codecs::openexr::OpenExrEncoder::new(&mut exr)
        .write_image(bytemuck_cast(&rgb), w, h, image::ExtendedColorType::Rgb32F)
        .unwrap();
    let exr = exr.into_inner();
    let dir = scratch("probe");
    let seeds = vec![hdr, exr];
    for (s, ext) in seeds.iter().zip(["hdr", "exr"]) {
        let p = write(&dir, &format!("seed.{ext}"), s);
        Environment::load_probe(&p).expect("the seeds load");
    }
    let counter = Cell::new(0usize);
    fuzz(
        "light probe",
        5,
        &seeds,
        &["-Y 99999 +X 99999\n"],
        |b| b,
        |b| {
            // the loader reads files: each mutant is written with the seed's extension
            let ext = if b.starts_with(b"#?") { "hdr" } else { "exr" };
            counter.set(counter.get() + 1);
            let p = write(&dir, &format!("m{}.{ext}", counter.get() % 4), b);
            Environment::load_probe(&p)
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
}

/// f32 samples as bytes (little-endian machine).
fn bytemuck_cast(v: &[f32]) -> &[u8] {
    // SAFETY: f32 has no padding and any byte pattern of it is a valid u8 sequence.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), std::mem::size_of_val(v)) }
}

// ---------------------------------------------------------------------------------------------
// Mapping files, state lines, take files
// ---------------------------------------------------------------------------------------------

#[test]
fn mapping_files() {
    let seed = r#"{"jawOpen": {"name": "MouthOpen", "scale": 1.2, "offset": -0.1, "clamp": [0, 1]},
 "tongueOut": {"drop": true},
 "eyeBlink_L": {"name": "EyeBlinkLeft"},
 "*": {"clamp": [0, 1]}}"#;
    ferncap_core::mapping::Mapping::parse(seed).expect("the seed parses");
    let tokens = [
        TEXT_TOKENS,
        &[
            "\"clamp\": [1, 0]",
            "\"scale\": 1e39",
            "\"drop\": false",
            "\"*\": {}",
            "\"name\": \"\"",
        ],
    ]
    .concat();
    fuzz_with(
        "mapping",
        6,
        &[seed.as_bytes().to_vec()],
        &tokens,
        json_mutant,
        |b| b,
        |b| ferncap_core::mapping::Mapping::parse(&String::from_utf8_lossy(b)).map(|_| ()),
    );
}

fn state_line() -> Vec<u8> {
    // Parsed from JSON, so that fields added to StateRecord later need no change here.
    let text = r#"{"frame":12,"pts_ns":200000000,"weights":{"jawOpen":0.52,"eyeBlink_L":0.0,"mouthSmile_R":1.0},"rotation":[0.0,0.01,0.0,0.99995],"translation_mm":[0.3,-1.2,0.8],"confidence":0.93,"tracking":true}"#;
    StateRecord::from_line(text).unwrap().to_line().into_bytes()
}

#[test]
fn state_lines() {
    let line = state_line();
    fuzz_with(
        "state line",
        7,
        &[line],
        TEXT_TOKENS,
        json_mutant,
        |b| b,
        |b| {
            // the elements' parser and the take reader's
            let r = gstferncap::common::parse_state_buffer(b);
            let _ = StateRecord::from_line(&String::from_utf8_lossy(b));
            r.map(|_| ())
        },
    );
}

#[test]
fn take_files() {
    let dir = scratch("take");
    let mut take = Vec::new();
    for _ in 0..5 {
        take.extend_from_slice(&state_line());
    }
    let p = write(&dir, "seed.jsonl", &take);
    assert_eq!(read_take(&p).unwrap().len(), 5);
    fuzz(
        "take file",
        8,
        &[take],
        TEXT_TOKENS,
        |b| b,
        |b| {
            let p = write(&dir, "fuzz.jsonl", b);
            read_take(&p).map(|_| ()).map_err(|e| e.to_string())
        },
    );
}
