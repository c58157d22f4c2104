//! Example ferncap retargeting plugin: ferncap / ICT-FaceKit blendshapes → Apple ARKit's 52.
//!
//! Built as `libferncap_retarget_arkit.so` and loaded by the `retarget` element
//! (`retarget plugin=libferncap_retarget_arkit.so config="blink-gain=1.1"`). It shows what a
//! JSON mapping cannot express:
//!
//! - renaming: `eyeBlink_L` → `eyeBlinkLeft`, `jawOpen` → `jawOpen`;
//! - combination: ARKit's single `browInnerUp` is the max (or mean) of ICT's `browInnerUp_L`
//!   and `browInnerUp_R`, `cheekPuff` the mean of `cheekPuff_L` and `cheekPuff_R` (a rig that
//!   already has the combined name gives it directly);
//! - a corrective rule: ARKit's `mouthClose` closes the lips *relative to* `jawOpen`, so it is
//!   limited to `jawOpen` (more would push the lips through each other);
//! - a curve: `eyeBlink*` = clamp(blink-gain · w), for actors who never quite close their eyes;
//! - a target with no source (`tongueOut`) is 0;
//! - every value is clamped to [0, 1].
//!
//! Config: comma-separated `key=value`: `blink-gain` (default 1), `brow-inner` (`max` or
//! `mean`, default `max`), and, to test hosts, `test-fail` = `create`, `error`, `panic`, `nan`
//! or `count` (process fails, panics inside, returns NaN, or reports a wrong count). The head
//! pose is accepted and not used.
//!
//! Every exported function catches panics: none unwinds into the host.

use std::ffi::{CStr, CString, c_char, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};

use ferncap_retarget::abi::{ABI_VERSION, RetargetV1, STRUCT_SIZE, write_c_message};

/// ARKit's 52 blendshapes, in Apple's documented order.
pub const ARKIT_52: [&str; 52] = [
    "eyeBlinkLeft",
    "eyeLookDownLeft",
    "eyeLookInLeft",
    "eyeLookOutLeft",
    "eyeLookUpLeft",
    "eyeSquintLeft",
    "eyeWideLeft",
    "eyeBlinkRight",
    "eyeLookDownRight",
    "eyeLookInRight",
    "eyeLookOutRight",
    "eyeLookUpRight",
    "eyeSquintRight",
    "eyeWideRight",
    "jawForward",
    "jawLeft",
    "jawRight",
    "jawOpen",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthLeft",
    "mouthRight",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthFrownLeft",
    "mouthFrownRight",
    "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "browDownLeft",
    "browDownRight",
    "browInnerUp",
    "browOuterUpLeft",
    "browOuterUpRight",
    "cheekPuff",
    "cheekSquintLeft",
    "cheekSquintRight",
    "noseSneerLeft",
    "noseSneerRight",
    "tongueOut",
];

/// How one target is computed from the source weights (indices into them).
#[derive(Clone, Debug, PartialEq)]
enum Rule {
    /// No source: 0.
    Zero,
    Copy(usize),
    /// `blink-gain` · w.
    Blink(usize),
    Max(usize, usize),
    Mean(usize, usize),
    /// min(w, limit): mouthClose limited by jawOpen.
    Limit(usize, usize),
}

/// What `test-fail` makes the plugin do.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Fail {
    None,
    Error,
    Panic,
    Nan,
    Count,
}

#[derive(Debug)]
struct Settings {
    blink_gain: f32,
    brow_max: bool,
    fail: Fail,
    fail_create: bool,
}

fn parse_config(config: &str) -> Result<Settings, String> {
    let mut s = Settings {
        blink_gain: 1.0,
        brow_max: true,
        fail: Fail::None,
        fail_create: false,
    };
    for item in config.split(',').map(str::trim).filter(|i| !i.is_empty()) {
        let (k, v) = item
            .split_once('=')
            .ok_or_else(|| format!("config item {item:?} is not key=value"))?;
        match (k.trim(), v.trim()) {
            ("blink-gain", v) => {
                s.blink_gain = v
                    .parse::<f32>()
                    .ok()
                    .filter(|g| g.is_finite() && *g >= 0.0)
                    .ok_or_else(|| format!("blink-gain {v:?} is not a number ≥ 0"))?;
            }
            ("brow-inner", "max") => s.brow_max = true,
            ("brow-inner", "mean") => s.brow_max = false,
            ("brow-inner", v) => return Err(format!("brow-inner {v:?}: expected max or mean")),
            ("test-fail", "create") => s.fail_create = true,
            ("test-fail", "error") => s.fail = Fail::Error,
            ("test-fail", "panic") => s.fail = Fail::Panic,
            ("test-fail", "nan") => s.fail = Fail::Nan,
            ("test-fail", "count") => s.fail = Fail::Count,
            ("test-fail", v) => {
                return Err(format!(
                    "test-fail {v:?}: expected create, error, panic, nan or count"
                ));
            }
            (k, _) => {
                return Err(format!(
                    "unknown config key {k:?} (blink-gain, brow-inner, test-fail)"
                ));
            }
        }
    }
    Ok(s)
}

/// The source name ARKit's `target` reads: `eyeBlinkLeft` → `eyeBlink_L`.
fn ict_name(target: &str) -> String {
    if let Some(b) = target.strip_suffix("Left") {
        format!("{b}_L")
    } else if let Some(b) = target.strip_suffix("Right") {
        format!("{b}_R")
    } else {
        target.to_string()
    }
}

fn rules(sources: &[String], brow_max: bool) -> Vec<Rule> {
    let find = |n: &str| sources.iter().position(|s| s == n);
    ARKIT_52
        .iter()
        .map(|&t| {
            let pair = |base: &str| (find(&format!("{base}_L")), find(&format!("{base}_R")));
            match t {
                "browInnerUp" | "cheekPuff" if find(t).is_none() => match pair(t) {
                    (Some(l), Some(r)) if t == "browInnerUp" && brow_max => Rule::Max(l, r),
                    (Some(l), Some(r)) => Rule::Mean(l, r),
                    (Some(i), None) | (None, Some(i)) => Rule::Copy(i),
                    (None, None) => Rule::Zero,
                },
                "mouthClose" => match (find(&ict_name(t)), find("jawOpen")) {
                    (Some(c), Some(j)) => Rule::Limit(c, j),
                    (Some(c), None) => Rule::Copy(c),
                    _ => Rule::Zero,
                },
                _ => match find(&ict_name(t)).or_else(|| find(t)) {
                    Some(i) if t.starts_with("eyeBlink") => Rule::Blink(i),
                    Some(i) => Rule::Copy(i),
                    None => Rule::Zero,
                },
            }
        })
        .collect()
}

struct Instance {
    rules: Vec<Rule>,
    names: Vec<CString>,
    sources: usize,
    settings: Settings,
    error: CString,
}

impl Instance {
    fn new(config: &str, sources: Vec<String>) -> Result<Self, String> {
        let settings = parse_config(config)?;
        if settings.fail_create {
            return Err("test-fail=create: refusing to create an instance".into());
        }
        let names = ARKIT_52
            .iter()
            .map(|n| CString::new(*n).map_err(|e| e.to_string()))
            .collect::<Result<_, _>>()?;
        Ok(Instance {
            rules: rules(&sources, settings.brow_max),
            names,
            sources: sources.len(),
            settings,
            error: CString::default(),
        })
    }

    /// One frame into `out` (52 values); the number written.
    fn process(&self, w: &[f32], out: &mut [f32]) -> Result<usize, String> {
        match self.settings.fail {
            Fail::Error => return Err("test-fail=error: failing on purpose".into()),
            Fail::Panic => panic!("test-fail=panic: panicking on purpose"),
            _ => {}
        }
        let g = self.settings.blink_gain;
        for (o, r) in out.iter_mut().zip(&self.rules) {
            let v = match *r {
                Rule::Zero => 0.0,
                Rule::Copy(i) => w[i],
                Rule::Blink(i) => g * w[i],
                Rule::Max(a, b) => w[a].max(w[b]),
                Rule::Mean(a, b) => 0.5 * (w[a] + w[b]),
                Rule::Limit(c, j) => w[c].min(w[j]),
            };
            *o = v.clamp(0.0, 1.0);
        }
        match self.settings.fail {
            Fail::Nan => out[0] = f32::NAN,
            Fail::Count => return Ok(out.len() - 1),
            _ => {}
        }
        Ok(self.rules.len())
    }

    fn set_error(&mut self, msg: &str) {
        self.error = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    }
}

/// A panic payload as text.
fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

unsafe extern "C" fn create(
    config: *const c_char,
    source_names: *const *const c_char,
    n_source: u32,
    error: *mut c_char,
    error_len: u32,
) -> *mut c_void {
    let r = catch_unwind(|| -> Result<Box<Instance>, String> {
        let config = if config.is_null() {
            ""
        } else {
            // SAFETY: the host passes a NUL-terminated string (ABI).
            unsafe { CStr::from_ptr(config) }
                .to_str()
                .map_err(|_| "config is not UTF-8".to_string())?
        };
        if source_names.is_null() && n_source > 0 {
            return Err("no source names".into());
        }
        let mut sources = Vec::with_capacity(n_source as usize);
        for i in 0..n_source as usize {
            // SAFETY: the host passes n_source valid string pointers (ABI).
            let p = unsafe { *source_names.add(i) };
            if p.is_null() {
                return Err(format!("source name {i} is null"));
            }
            let s = unsafe { CStr::from_ptr(p) }
                .to_str()
                .map_err(|_| format!("source name {i} is not UTF-8"))?;
            sources.push(s.to_string());
        }
        Instance::new(config, sources).map(Box::new)
    });
    let msg = match r {
        Ok(Ok(inst)) => return Box::into_raw(inst).cast(),
        Ok(Err(m)) => m,
        Err(p) => format!("panic in create: {}", panic_message(&*p)),
    };
    // SAFETY: the host passes a buffer of error_len bytes (ABI).
    unsafe { write_c_message(error, error_len, &msg) };
    std::ptr::null_mut()
}

unsafe extern "C" fn target_count(instance: *mut c_void) -> u32 {
    if instance.is_null() {
        return 0;
    }
    // SAFETY: a pointer from `create`; reading a Vec length cannot panic.
    unsafe { &*instance.cast::<Instance>() }.names.len() as u32
}

unsafe extern "C" fn target_name(instance: *mut c_void, index: u32) -> *const c_char {
    if instance.is_null() {
        return std::ptr::null();
    }
    // SAFETY: a pointer from `create`.
    let inst = unsafe { &*instance.cast::<Instance>() };
    inst.names
        .get(index as usize)
        .map_or(std::ptr::null(), |n| n.as_ptr())
}

unsafe extern "C" fn process(
    instance: *mut c_void,
    weights: *const f32,
    n_source: u32,
    _pose: *const f32,
    out: *mut f32,
    n_out: u32,
) -> i32 {
    if instance.is_null() {
        return -1;
    }
    // SAFETY: a pointer from `create`, used by one thread at a time (ABI).
    let inst = unsafe { &mut *instance.cast::<Instance>() };
    if weights.is_null() || out.is_null() {
        inst.set_error("null weights or output");
        return -1;
    }
    if n_source as usize != inst.sources || (n_out as usize) < inst.names.len() {
        let m = format!(
            "{n_source} weights for {} sources, room for {n_out} of {} values",
            inst.sources,
            inst.names.len()
        );
        inst.set_error(&m);
        return -1;
    }
    // SAFETY: arrays of the lengths the host states (ABI).
    let w = unsafe { std::slice::from_raw_parts(weights, n_source as usize) };
    let o = unsafe { std::slice::from_raw_parts_mut(out, inst.names.len()) };
    let r = catch_unwind(AssertUnwindSafe(|| inst.process(w, o)));
    match r {
        Ok(Ok(n)) => n as i32,
        Ok(Err(m)) => {
            inst.set_error(&m);
            -2
        }
        Err(p) => {
            let m = format!("panic in process: {}", panic_message(&*p));
            inst.set_error(&m);
            -3
        }
    }
}

unsafe extern "C" fn last_error(instance: *mut c_void) -> *const c_char {
    if instance.is_null() {
        return std::ptr::null();
    }
    // SAFETY: a pointer from `create`.
    let inst = unsafe { &*instance.cast::<Instance>() };
    if inst.error.is_empty() {
        std::ptr::null()
    } else {
        inst.error.as_ptr()
    }
}

unsafe extern "C" fn destroy(instance: *mut c_void) {
    if !instance.is_null() {
        // SAFETY: a pointer from `create`, destroyed once (ABI). Dropping plain data does not
        // panic.
        drop(unsafe { Box::from_raw(instance.cast::<Instance>()) });
    }
}

static TABLE: RetargetV1 = RetargetV1 {
    abi_version: ABI_VERSION,
    struct_size: STRUCT_SIZE,
    name: c"arkit-52".as_ptr(),
    create: Some(create),
    target_count: Some(target_count),
    target_name: Some(target_name),
    process: Some(process),
    last_error: Some(last_error),
    destroy: Some(destroy),
};

/// The plugin's entry point: the table, or null for a host of another ABI version.
///
/// # Safety
/// Callable from any thread; it only returns a pointer to static data.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ferncap_retarget_v1(host_abi_version: u32) -> *const RetargetV1 {
    if host_abi_version == ABI_VERSION {
        &TABLE
    } else {
        std::ptr::null()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ict() -> Vec<String> {
        [
            "browInnerUp_L",
            "browInnerUp_R",
            "cheekPuff_L",
            "cheekPuff_R",
            "eyeBlink_L",
            "eyeBlink_R",
            "jawOpen",
            "mouthClose",
            "mouthSmile_L",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    }

    fn at(name: &str) -> usize {
        ARKIT_52.iter().position(|n| *n == name).unwrap()
    }

    #[test]
    fn rules_rename_combine_and_correct() {
        let inst = Instance::new("blink-gain=1.5", ict()).unwrap();
        let w = [0.2, 0.6, 0.1, 0.3, 0.5, 0.8, 0.3, 0.7, 0.9];
        let mut out = [0.0; 52];
        assert_eq!(inst.process(&w, &mut out).unwrap(), 52);
        assert_eq!(out[at("browInnerUp")], 0.6);
        assert!((out[at("cheekPuff")] - 0.2).abs() < 1e-6);
        assert_eq!(out[at("eyeBlinkLeft")], 0.75);
        assert_eq!(out[at("eyeBlinkRight")], 1.0, "clamped");
        assert_eq!(out[at("mouthClose")], 0.3, "limited by jawOpen");
        assert_eq!(out[at("mouthSmileLeft")], 0.9);
        assert_eq!(out[at("mouthSmileRight")], 0.0, "no source");
        assert_eq!(out[at("tongueOut")], 0.0);
        let mean = Instance::new("brow-inner=mean", ict()).unwrap();
        mean.process(&w, &mut out).unwrap();
        assert!((out[at("browInnerUp")] - 0.4).abs() < 1e-6);
        // a rig with the combined names reads them directly
        let combined = vec!["browInnerUp".to_string(), "cheekPuff".to_string()];
        let inst = Instance::new("", combined).unwrap();
        inst.process(&[0.4, 0.5], &mut out).unwrap();
        assert_eq!((out[at("browInnerUp")], out[at("cheekPuff")]), (0.4, 0.5));
    }

    #[test]
    fn bad_configs_say_what_is_wrong() {
        for (c, why) in [
            ("blink-gain=x", "blink-gain"),
            ("brow-inner=min", "brow-inner"),
            ("speed=2", "unknown config key"),
            ("oops", "key=value"),
        ] {
            let e = Instance::new(c, ict()).err().unwrap();
            assert!(e.contains(why), "{c}: {e}");
        }
    }
}
