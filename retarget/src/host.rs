//! The host side: loading a plugin with `libloading` and calling it safely.
//!
//! [`Plugin::load`] opens the library, finds `ferncap_retarget_v1`, and checks the table it
//! returns (version, size, every function present, a UTF-8 name). [`Plugin::instantiate`]
//! creates an instance for a list of source blendshape names and reads its target names.
//! [`Instance::process`] runs one frame and checks what came back: the count the plugin
//! reports, and that every value is finite. Nothing allocates per frame.
//!
//! Panics: the host passes no callbacks to a plugin, so no host code runs inside a plugin call
//! and nothing of the host can unwind through it. A plugin must not unwind out of its
//! functions (Rust aborts the process if a panic reaches an `extern "C"` boundary); the
//! example plugin shows how to catch panics and report them as errors.

use std::ffi::{CStr, CString, c_char, c_void};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::abi::{ABI_VERSION, ENTRY_SYMBOL, EntryV1, POSE_LEN, RetargetV1, STRUCT_SIZE};

/// What can go wrong with a plugin. Messages name the file and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("retarget plugin {}: no such file", .0.display())]
    NotFound(PathBuf),
    #[error("retarget plugin {path}: cannot be loaded: {why}", path = .0.display(), why = .1)]
    Load(PathBuf, String),
    #[error(
        "retarget plugin {path}: has no symbol ferncap_retarget_v1 (not a ferncap retargeting plugin, or built for another ABI): {why}",
        path = .0.display(), why = .1
    )]
    MissingSymbol(PathBuf, String),
    #[error("retarget plugin {path}: ABI mismatch: {why}", path = .0.display(), why = .1)]
    Abi(PathBuf, String),
    #[error("retarget plugin {0:?}: create failed: {1}")]
    Create(String, String),
    #[error("retarget plugin {0:?}: {1}")]
    Targets(String, String),
    #[error("retarget plugin {0:?}: invalid input: {1}")]
    Input(String, String),
    #[error("retarget plugin {0:?}: process failed (code {1}): {2}")]
    Process(String, i32, String),
    #[error("retarget plugin {0:?}: wrote {1} values for {2} targets")]
    Count(String, i32, usize),
    #[error("retarget plugin {0:?}: returned a non-finite value {2} for target {1:?}")]
    NonFinite(String, String, f32),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A loaded plugin: the library and its checked function table.
pub struct Plugin {
    // Kept alive while any instance exists (instances hold an `Arc<Plugin>`).
    _lib: libloading::Library,
    table: &'static RetargetV1,
    name: String,
    path: PathBuf,
}

// SAFETY: the table is immutable static data of the loaded library, which stays loaded while
// this value exists; libloading's Library is Send + Sync.
unsafe impl Send for Plugin {}
unsafe impl Sync for Plugin {}

impl std::fmt::Debug for Plugin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Plugin")
            .field("name", &self.name)
            .field("path", &self.path)
            .finish()
    }
}

impl Plugin {
    /// Loads the shared library at `path` and checks its `ferncap_retarget_v1` table.
    pub fn load(path: &Path) -> Result<Arc<Plugin>> {
        if !path.exists() {
            return Err(Error::NotFound(path.to_path_buf()));
        }
        // A name without a slash would be searched on the library path; make it explicit.
        let open = if path.components().count() == 1 {
            Path::new(".").join(path)
        } else {
            path.to_path_buf()
        };
        // SAFETY: loading a library runs its initialisers; that is what a plugin is for, and
        // the user named this file.
        let lib = unsafe { libloading::Library::new(&open) }
            .map_err(|e| Error::Load(path.to_path_buf(), e.to_string()))?;
        // SAFETY: the symbol is declared with the ABI's signature; the table is checked below.
        let table_ptr = unsafe {
            let entry: libloading::Symbol<EntryV1> = lib
                .get(ENTRY_SYMBOL)
                .map_err(|e| Error::MissingSymbol(path.to_path_buf(), e.to_string()))?;
            entry(ABI_VERSION)
        };
        let abi = |m: String| Error::Abi(path.to_path_buf(), m);
        if table_ptr.is_null() {
            return Err(abi(format!(
                "ferncap_retarget_v1({ABI_VERSION}) returned null: the plugin does not serve ABI version {ABI_VERSION}"
            )));
        }
        // SAFETY: non-null; the plugin promises a static table. The first two fields are read
        // before anything else so a table of another version is refused without reading past
        // its end.
        let (version, size) = unsafe { ((*table_ptr).abi_version, (*table_ptr).struct_size) };
        if version != ABI_VERSION {
            return Err(abi(format!(
                "the plugin speaks ABI version {version}, this host version {ABI_VERSION}"
            )));
        }
        if size < STRUCT_SIZE {
            return Err(abi(format!(
                "the plugin's table is {size} bytes, version {ABI_VERSION} needs {STRUCT_SIZE}"
            )));
        }
        // SAFETY: version and size checked: the table has every field of RetargetV1, and it
        // lives as long as the library, which `Plugin` keeps loaded.
        let table: &'static RetargetV1 = unsafe { &*table_ptr };
        let missing: Vec<&str> = [
            ("create", table.create.is_none()),
            ("target_count", table.target_count.is_none()),
            ("target_name", table.target_name.is_none()),
            ("process", table.process.is_none()),
            ("last_error", table.last_error.is_none()),
            ("destroy", table.destroy.is_none()),
        ]
        .iter()
        .filter(|(_, m)| *m)
        .map(|(n, _)| *n)
        .collect();
        if !missing.is_empty() {
            return Err(abi(format!(
                "the table has no function {}",
                missing.join(", ")
            )));
        }
        // SAFETY: a non-null name must be a NUL-terminated static string (ABI).
        let name = if table.name.is_null() {
            return Err(abi("the table has no name".into()));
        } else {
            unsafe { CStr::from_ptr(table.name) }
                .to_str()
                .map_err(|_| abi("the plugin's name is not UTF-8".into()))?
                .to_string()
        };
        Ok(Arc::new(Plugin {
            _lib: lib,
            table,
            name,
            path: path.to_path_buf(),
        }))
    }

    /// The plugin's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The file it was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A new instance for frames with weights named `source_names`, configured by `config`.
    pub fn instantiate(
        self: &Arc<Self>,
        config: &str,
        source_names: &[String],
    ) -> Result<Instance> {
        let input = |m: String| Error::Input(self.name.clone(), m);
        let config =
            CString::new(config).map_err(|_| input("the config holds a NUL character".into()))?;
        let names: Vec<CString> = source_names
            .iter()
            .map(|n| {
                CString::new(n.as_str())
                    .map_err(|_| input(format!("blendshape name {n:?} holds a NUL character")))
            })
            .collect::<Result<_>>()?;
        let ptrs: Vec<*const c_char> = names.iter().map(|n| n.as_ptr()).collect();
        let n_source =
            u32::try_from(ptrs.len()).map_err(|_| input(format!("{} source names", ptrs.len())))?;
        let mut err = vec![0 as c_char; 1024];
        let (create, count, name_fn) = match (
            self.table.create,
            self.table.target_count,
            self.table.target_name,
        ) {
            (Some(a), Some(b), Some(c)) => (a, b, c),
            // Checked at load.
            _ => return Err(Error::Abi(self.path.clone(), "incomplete table".into())),
        };
        // SAFETY: valid NUL-terminated strings and an array of n_source of them, alive for the
        // call; an error buffer of err.len() bytes.
        let handle = unsafe {
            create(
                config.as_ptr(),
                ptrs.as_ptr(),
                n_source,
                err.as_mut_ptr(),
                err.len() as u32,
            )
        };
        if handle.is_null() {
            // The plugin may not have terminated the buffer: force a NUL at the end.
            if let Some(last) = err.last_mut() {
                *last = 0;
            }
            // SAFETY: NUL-terminated (forced above).
            let msg = unsafe { CStr::from_ptr(err.as_ptr()) }
                .to_string_lossy()
                .into_owned();
            let msg = if msg.is_empty() {
                "no reason given".to_string()
            } else {
                msg
            };
            return Err(Error::Create(self.name.clone(), msg));
        }
        let mut inst = Instance {
            plugin: self.clone(),
            handle,
            sources: source_names.len(),
            targets: Vec::new(),
            out: Vec::new(),
        };
        // SAFETY: a live instance.
        let n = unsafe { count(handle) } as usize;
        let targets_err = |m: String| Error::Targets(self.name.clone(), m);
        if n == 0 {
            return Err(targets_err("the plugin has no targets".into()));
        }
        if n > 1 << 16 {
            return Err(targets_err(format!("{n} targets is implausible")));
        }
        for i in 0..n {
            // SAFETY: a live instance, index < count.
            let p = unsafe { name_fn(handle, i as u32) };
            if p.is_null() {
                return Err(targets_err(format!("target {i} has no name")));
            }
            // SAFETY: non-null NUL-terminated string valid until destroy (ABI).
            let s = unsafe { CStr::from_ptr(p) }
                .to_str()
                .map_err(|_| targets_err(format!("target {i}'s name is not UTF-8")))?;
            if s.is_empty() {
                return Err(targets_err(format!("target {i} has an empty name")));
            }
            if inst.targets.iter().any(|t| t == s) {
                return Err(targets_err(format!("target name {s:?} appears twice")));
            }
            inst.targets.push(s.to_string());
        }
        inst.out = vec![0.0; n];
        Ok(inst)
    }
}

/// A plugin instance for one list of source names. Dropping it destroys the instance.
pub struct Instance {
    plugin: Arc<Plugin>,
    handle: *mut c_void,
    sources: usize,
    targets: Vec<String>,
    out: Vec<f32>,
}

// SAFETY: the ABI lets an instance be used from any thread, one at a time; `&mut self` on
// every call that touches it enforces one at a time.
unsafe impl Send for Instance {}

impl Instance {
    /// The target names, in output order.
    pub fn targets(&self) -> &[String] {
        &self.targets
    }

    /// The target names and the values of the last successful [`Self::process`].
    pub fn output(&self) -> (&[String], &[f32]) {
        (&self.targets, &self.out)
    }

    /// How many source weights `process` takes.
    pub fn source_count(&self) -> usize {
        self.sources
    }

    pub fn plugin(&self) -> &Arc<Plugin> {
        &self.plugin
    }

    /// One frame: `weights` in source order and the pose (qx, qy, qz, qw, tx, ty, tz mm) in;
    /// the target values, in [`Self::targets`] order, out. Checks the count the plugin
    /// reports and that every value is finite.
    pub fn process(&mut self, weights: &[f32], pose: &[f32; POSE_LEN]) -> Result<&[f32]> {
        let name = &self.plugin.name;
        if weights.len() != self.sources {
            return Err(Error::Input(
                name.clone(),
                format!(
                    "{} weights for {} source names",
                    weights.len(),
                    self.sources
                ),
            ));
        }
        let Some(process) = self.plugin.table.process else {
            return Err(Error::Abi(self.plugin.path.clone(), "no process".into()));
        };
        // Poison the output so a plugin that reports success without writing is caught.
        self.out.fill(f32::NAN);
        // SAFETY: a live instance; arrays of the stated lengths, alive for the call.
        let written = unsafe {
            process(
                self.handle,
                weights.as_ptr(),
                self.sources as u32,
                pose.as_ptr(),
                self.out.as_mut_ptr(),
                self.out.len() as u32,
            )
        };
        if written < 0 {
            return Err(Error::Process(name.clone(), written, self.last_error()));
        }
        if written as usize != self.out.len() {
            return Err(Error::Count(name.clone(), written, self.out.len()));
        }
        if let Some(i) = self.out.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite(
                name.clone(),
                self.targets[i].clone(),
                self.out[i],
            ));
        }
        Ok(&self.out)
    }

    fn last_error(&self) -> String {
        let Some(f) = self.plugin.table.last_error else {
            return "no reason given".into();
        };
        // SAFETY: a live instance.
        let p = unsafe { f(self.handle) };
        if p.is_null() {
            return "no reason given".into();
        }
        // SAFETY: non-null NUL-terminated string valid until the next call (ABI).
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        if let Some(destroy) = self.plugin.table.destroy {
            // SAFETY: a live instance, destroyed once; the library is still loaded (we hold
            // an Arc<Plugin>).
            unsafe { destroy(self.handle) };
        }
    }
}

/// Where a cdylib built in this workspace lies, for tests and benchmarks: `lib<name>.so` in
/// the cargo profile folder of the running executable (`target/<profile>/deps/exe` →
/// `target/<profile>`).
pub fn built_library(name: &str) -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let mut dir = exe.parent()?;
    if dir.ends_with("deps") {
        dir = dir.parent()?;
    }
    let p = dir.join(format!("lib{name}.so"));
    p.exists().then_some(p)
}
