//! A steady-state perception cycle (rectify, match, segment, plan) on a
//! twin render allocates nothing but what tract's inference allocates:
//! every buffer of ours is sized at start-up or on the first frames.
//!
//! tract 0.23 cannot run a plan without allocating: every op's `eval`
//! returns a freshly allocated output tensor (there is no way to hand an op
//! its output buffer), and some ops build per-run scratch on top: for
//! models/segment.onnx 137 allocations per run, all inside op evaluations,
//! none in the plan's own bookkeeping (`tract_allocations_by_op` below
//! prints the table: DepthWiseConv 74 in 7 nodes, its output plus a zone
//! scanner list and one coordinate box per padding zone; OptMatMul 20 in
//! 10, output plus a fused-op list longer than its inline capacity;
//! DirectSpatialConv 20 in 1; IntoShape 16 in 16, a copy of a shared input;
//! NearestUpsample 4, OptAddUnicast 2, OptMaxByScalar 1). So the test
//! counts three things per frame and asserts them equal: the whole chain,
//! a second segmenter alone on the same rectified image, and tract's plan
//! alone on the same input. Equal counts mean that the chain outside
//! tract's run (rectify, stereo, the segmenter's pre- and post-processing,
//! fusion, planning) allocates nothing.
//!
//! The counter is process-wide, because the stereo matcher's workers
//! allocate on their own threads; the tests of this file take turns.
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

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

/// The counter is process-wide: the tests of this file run one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

#[test]
fn a_steady_state_perception_cycle_allocates_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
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

    let mut tract = TractAlone::load(&model);
    let mut chain = [0; COUNTED_FRAMES];
    let mut network = [0; COUNTED_FRAMES];
    let mut inference = [0; COUNTED_FRAMES];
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
        counted(&mut inference[frame], || tract.run());
    }
    assert!(
        inference[0] > 0,
        "tract allocated nothing: count the chain alone"
    );
    assert_eq!(
        network, inference,
        "allocations per frame: segmenter alone vs. tract's plan alone"
    );
    assert_eq!(
        chain, inference,
        "allocations per frame: chain vs. tract's plan alone"
    );
}

/// tract's own plan of the shipped model, on an input of its size.
struct TractAlone {
    state: tract_onnx::prelude::TypedSimpleState,
    input: std::sync::Arc<tract_onnx::prelude::Tensor>,
}

impl TractAlone {
    fn load(model: &Path) -> TractAlone {
        use tract_onnx::prelude::*;
        let plan = tract_onnx::onnx()
            .model_for_path(model)
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .unwrap();
        let fact = plan.model().input_fact(0).unwrap();
        let shape = fact.shape.as_concrete().unwrap().to_vec();
        let mut alone = TractAlone {
            state: plan.spawn().unwrap(),
            input: Arc::new(Tensor::zero::<f32>(&shape).unwrap()),
        };
        for _ in 0..WARM_UP_FRAMES {
            alone.run();
        }
        alone
    }

    fn run(&mut self) {
        use tract_onnx::prelude::*;
        let outputs = self
            .state
            .run(tvec![TValue::from_const(self.input.clone())])
            .unwrap();
        assert_eq!(outputs.len(), 1);
    }
}

/// Not a check but the record of what tract allocates, op by op: one
/// warm run of models/segment.onnx through tract's own plan, with every
/// node's evaluation counted apart from the plan's bookkeeping.
#[test]
#[ignore = "diagnostic: cargo test --workspace --test perception_alloc -- --ignored --nocapture tract_allocations_by_op"]
fn tract_allocations_by_op() {
    use std::collections::BTreeMap;
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::plan::eval;

    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/segment.onnx");
    let TractAlone { mut state, input } = TractAlone::load(&model);
    // (nodes, allocations) per op name; recorded with counting off.
    let mut by_op: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut whole = 0;
    counted(&mut whole, || {
        state
            .run_plan_with_eval(
                tvec![TValue::from_const(input.clone())],
                |ctx, op_state, node, inputs| {
                    let before = ALLOCATIONS.load(Ordering::SeqCst);
                    let outputs = eval(ctx, op_state, node, inputs);
                    let made = ALLOCATIONS.load(Ordering::SeqCst) - before;
                    COUNTING.store(false, Ordering::SeqCst);
                    let entry = by_op.entry(node.op().name().to_string()).or_default();
                    entry.0 += 1;
                    entry.1 += made;
                    ALLOCATIONS.store(before + made, Ordering::SeqCst);
                    COUNTING.store(true, Ordering::SeqCst);
                    outputs
                },
            )
            .unwrap()
    });
    let in_ops: usize = by_op.values().map(|(_, a)| a).sum();
    let nodes: usize = by_op.values().map(|(n, _)| n).sum();
    println!(
        "tract run of {}: {whole} allocations, {in_ops} in {nodes} op evaluations, {} in the plan",
        model.display(),
        whole - in_ops
    );
    println!("{:<24} {:>5} {:>11}", "op", "nodes", "allocations");
    for (op, (n, a)) in &by_op {
        println!("{op:<24} {n:>5} {a:>11}");
    }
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
