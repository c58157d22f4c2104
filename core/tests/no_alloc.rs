//! §4.2 asks for no allocation per frame. This test binary counts every heap allocation made
//! by any thread (a counting global allocator) while the tracker and the temporal filter run
//! on rendered frames in the steady state, and asserts there are none. It is its own test binary so that no other
//! test allocates while the counter is armed.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use ferncap_core::camera::CameraRig;
use ferncap_core::dataset::performance::{Performance, PerformanceSpec};
use ferncap_core::filter::{FilterSettings, TemporalFilter};
use ferncap_core::regress::TrainSettings;
use ferncap_core::render::{Lighting, RenderSettings, Renderer};
use ferncap_core::rig::{DeformedMesh, Rig};
use ferncap_core::test_support::{basic_design, train_small};
use ferncap_core::track::{TrackSettings, Tracker};

struct Counting;

static ARMED: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static LAST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            LAST.store(layout.size(), Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn tracking_allocates_nothing_per_frame() {
    allocates_nothing_per_frame(0);
}

/// The same with local normalisation, whose views keep a second, plain copy.
#[test]
fn tracking_a_locally_normalised_model_allocates_nothing_per_frame() {
    allocates_nothing_per_frame(16);
}

// The two tests share the counter: they run one after the other (`ARMED` is raised only
// inside one tracking loop at a time).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn allocates_nothing_per_frame(local_norm: u32) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    ALLOCATIONS.store(0, Ordering::SeqCst);
    let rig = Rig::default_actor();
    let cams = CameraRig::load("helmet-wide", rig.face_center()).unwrap();
    let design = basic_design(12);
    let settings = TrainSettings {
        stages: 3,
        ferns: 30,
        points: 400,
        local_norm,
        ..TrainSettings::default()
    };
    let model = Arc::new(train_small(&rig, &cams, &design, &settings).unwrap().1);

    // A short test performance, rendered up front.
    let mut spec = PerformanceSpec::parse("seed=3").unwrap();
    spec.frames = 40;
    let perf = Performance::generate(&spec, &rig.blendshape_names(), &design, cams.depth_axis());
    let (w, h) = cams.view_size();
    let len = (w * h) as usize * cams.len();
    let mut frames = vec![0u8; len * perf.len()];
    let (mut renderer, mut mesh) = (Renderer::new(), DeformedMesh::default());
    let light = Lighting::load("studio").unwrap();
    for (i, out) in frames.chunks_mut(len).enumerate() {
        let s = perf.state(i);
        rig.deform(&s.weights, &mut mesh);
        renderer.render(
            &rig,
            &mesh,
            &s.pose(),
            &cams,
            &light,
            &RenderSettings::default(),
            i as u64,
            out,
        );
    }

    let mut tracker = Tracker::new(model, TrackSettings::default()).unwrap();
    let mut filter = TemporalFilter::new(FilterSettings::default());
    // Warm-up: the first frames size the pyramid, the thread pool and the filter's history
    // (a reset in the middle returns its states for reuse).
    for (i, f) in frames.chunks(len).take(12).enumerate() {
        let r = tracker.track_frame(f).unwrap();
        if i == 6 {
            filter.reset();
        }
        filter.push(&r.state);
    }
    filter.reset();
    let warm = 12;
    // The loop runs on a pool thread, as rayon work should: called from outside the pool,
    // each parallel section goes through rayon's global injector, whose queue (crossbeam)
    // allocates one 1.5 KB block per 63 jobs. That is rayon's, amortised, and not per frame.
    let tracked = rayon::scope(|_| {
        let mut tracked = 0;
        ARMED.store(true, Ordering::SeqCst);
        for f in frames.chunks(len).skip(warm) {
            let r = tracker.track_frame(f).unwrap();
            tracked += r.tracking as usize;
            if !r.tracking {
                filter.reset();
            }
            std::hint::black_box(filter.push(&r.state));
        }
        ARMED.store(false, Ordering::SeqCst);
        tracked
    });
    let n = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(tracked > 0, "the tracker must track some frames");
    assert_eq!(
        n,
        0,
        "{n} heap allocations while tracking {} frames (the last of {} bytes)",
        perf.len() - warm,
        LAST.load(Ordering::SeqCst)
    );
}
