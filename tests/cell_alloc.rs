//! A steady-state pick cycle of the cell, recorded to the event log,
//! allocates nothing.
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell as StdCell;

use pickcell::cell::{
    Action, Cell, CellConfig, Event, Millis, PickTarget, Pose, State, ToolKind, MAX_ACTIONS,
};
use pickcell::replay::{LogLimits, RotatingLog};

struct Counting;

thread_local! {
    static COUNTING: StdCell<bool> = const { StdCell::new(false) };
    static ALLOCATIONS: StdCell<u64> = const { StdCell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Answers whatever the cell asked for: the arm completes every command,
/// frames arrive, every pick succeeds.
struct World {
    now: Millis,
    frame: u64,
    in_bin: u16,
    in_tray: u16,
    pending: Option<Event>,
}

impl World {
    fn react(&mut self, action: &Action) {
        self.pending = match *action {
            Action::Home { id } | Action::MoveTo { id, .. } | Action::Tool { id, .. } => {
                Some(Event::CommandDone { id })
            }
            Action::RequestFrame => {
                self.frame += 1;
                Some(Event::FrameArrived {
                    seq: self.frame,
                    captured: self.now,
                })
            }
            Action::Perceive { frame_seq, check } => {
                if check.is_some() {
                    self.in_bin -= 1;
                    self.in_tray += 1;
                }
                Some(Event::Perceived {
                    frame_seq,
                    in_bin: self.in_bin,
                    in_tray: self.in_tray,
                    occupied: false,
                })
            }
            Action::Plan { frame_seq, epoch } => Some(Event::PlanReady {
                epoch,
                frame_seq,
                target: PickTarget {
                    workpiece: self.in_tray,
                    pose: Pose {
                        x_um: 200_000 + self.in_tray as i32 * 5_000,
                        y_um: 0,
                        z_um: 5_000,
                        r_mdeg: 0,
                    },
                    tool: ToolKind::Suction,
                },
            }),
            _ => self.pending,
        };
    }
}

/// One event into the cell and the log, as the controller's loop does it.
fn step(cell: &mut Cell, log: &mut RotatingLog, world: &mut World) {
    let event = match world.pending.take() {
        Some(event) => event,
        None => {
            world.now = cell.poll_timeout().expect("a deadline while running");
            Event::Tick
        }
    };
    cell.handle(world.now, event);
    let mut actions = heapless::Vec::<Action, MAX_ACTIONS>::new();
    while let Some(action) = cell.poll_action() {
        world.react(&action);
        actions.push(action).unwrap();
    }
    log.record(world.now, &event, &actions, cell).unwrap();
}

#[test]
fn a_steady_state_cycle_allocates_nothing() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("cell_alloc");
    let _ = std::fs::remove_dir_all(&dir);
    let limits = LogLimits {
        max_bytes: 1 << 30,
        max_files: 2,
    };
    let mut cell = Cell::new(CellConfig::default(), Millis(0));
    let mut log = RotatingLog::open(&dir, limits, &cell).unwrap();
    let mut world = World {
        now: Millis(0),
        frame: 0,
        in_bin: 1_000,
        in_tray: 0,
        pending: Some(Event::ArmReady { holding: None }),
    };
    // Warm up: boot, home and two picks (buffers reach their size).
    while cell.counts().picks < 2 {
        step(&mut cell, &mut log, &mut world);
    }
    COUNTING.with(|c| c.set(true));
    let mut steps = 0;
    while cell.counts().picks < 20 {
        step(&mut cell, &mut log, &mut world);
        steps += 1;
    }
    COUNTING.with(|c| c.set(false));
    assert_eq!(cell.state(), State::Plan);
    assert!(steps > 200, "{steps} steps");
    assert_eq!(
        ALLOCATIONS.with(|a| a.get()),
        0,
        "allocations in {steps} steps"
    );
}
