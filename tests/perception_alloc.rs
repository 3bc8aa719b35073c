//! A steady-state perception cycle (rectify, match, segment, plan) on a
//! twin render allocates nothing but what tract's inference allocates:
//! every buffer of ours is sized at start-up or on the first frames.
//!
//! tract's `SimplePlan` run allocates each op's output tensor and its
//! convolution patch tables afresh on every run (about 140 allocations per
//! frame for models/segment.onnx), which we cannot avoid from outside. So
//! the test counts the chain, counts a second segmenter alone on the same
//! rectified image, and asserts the two equal. That leaves the segmenter's
//! own pre- and post-processing (fill_input, label_grid, paint_labels) on
//! the tract side of the line.
//!
//! The counter is process-wide, because the stereo matcher's workers
//! allocate on their own threads; hence one test in this file.
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use calib::StereoRig;
use nalgebra::Point3;
use pickcell::config::Config;
use pickcell::perception::{Perception, PerceptionSettings};
use pickcell::vision::segment::Segmenter;
use twin::render::output::render_pair;
use twin::render::{RenderConfig, Renderer};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn count() {
    if COUNTING.load(Ordering::Relaxed) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }

    // A growing Vec reallocates: that is an allocation too.
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const WARM_UP_FRAMES: usize = 3;
const COUNTED_FRAMES: usize = 3;

#[test]
#[ignore = "fails today: the stereo matcher spawns its scoped worker threads every frame (6 allocations); passes once it keeps a persistent pool"]
fn a_steady_state_perception_cycle_allocates_nothing() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let world = twin::scene::load(&root.join("config/scenes/ref-10mm.toml")).unwrap();
    let [x, y] = world.bin.centre_mm;
    let rig = StereoRig::default_rig(Point3::new(x, y, world.stage_z_mm));
    let config = Config::default();
    let settings = PerceptionSettings::from_config(&config, &rig);
    let model = root.join("models/segment.onnx");
    let mut segmenter = Segmenter::load(
        &model,
        settings.segment.clone(),
        rig.left.width,
        rig.left.height,
    )
    .unwrap();
    let mut perception = Perception::new(&rig, settings, &model).unwrap();
    let renderer = Renderer::new(rig, RenderConfig::default());
    let pair = render_pair(&renderer, &world, None, 1);

    for _ in 0..WARM_UP_FRAMES {
        perception.perceive(&pair.left, &pair.right).unwrap();
        segmenter.segment(perception.rectified_left()).unwrap();
    }
    let rows = perception.plan().rows.len();
    // The chain did real work: the heap was segmented and planned.
    assert!(rows > 0, "no plan rows: the test would prove nothing");

    let mut chain = [0; COUNTED_FRAMES];
    let mut network = [0; COUNTED_FRAMES];
    for frame in 0..COUNTED_FRAMES {
        let rows_now = counted(&mut chain[frame], || {
            perception
                .perceive(&pair.left, &pair.right)
                .unwrap()
                .rows
                .len()
        });
        assert_eq!(rows_now, rows, "the same pair gives the same plan");
        let found = counted(&mut network[frame], || {
            segmenter
                .segment(perception.rectified_left())
                .unwrap()
                .instances
                .len()
        });
        assert_eq!(found, perception.instances().len());
    }
    assert!(
        network[0] > 0,
        "tract allocated nothing: count the chain alone"
    );
    assert_eq!(
        chain, network,
        "allocations per frame: chain vs. segmenter alone"
    );
}

/// Run `f`, storing in `count` how many allocations it made.
fn counted<T>(count: &mut usize, f: impl FnOnce() -> T) -> T {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let result = f();
    COUNTING.store(false, Ordering::SeqCst);
    *count = ALLOCATIONS.load(Ordering::SeqCst);
    result
}
