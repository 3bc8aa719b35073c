//! Persistent worker threads: one per row band except the last, which the
//! calling thread matches itself. The threads are started once, by
//! [`super::StereoMatcher::new`]; a frame hands them raw views of the images
//! and of the output under a mutex and waits on a condition variable until
//! every band is done, so a steady-state frame allocates nothing.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use super::BandWorker;

/// The images and the output of one frame, as raw parts.
#[derive(Clone, Copy)]
struct Frame {
    left: *const u8,
    right: *const u8,
    pixels: usize,
    out: *mut u16,
}

// SAFETY: a Frame is only read by the workers between `Pool::run`'s start
// and its wait for the end of the frame, while `run` holds the borrows the
// pointers come from; each worker writes only its own band's rows of `out`.
unsafe impl Send for Frame {}

struct State {
    /// Incremented per frame; a worker runs once per new value.
    generation: u64,
    frame: Option<Frame>,
    /// Workers still busy with the current frame.
    busy: usize,
    panicked: bool,
    stop: bool,
}

struct Shared {
    state: Mutex<State>,
    start: Condvar,
    done: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A worker's panic is caught outside the lock: the state stays sound.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

pub struct Pool {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl Pool {
    /// Start one thread per worker; each owns its worker for its lifetime.
    pub fn new(workers: Vec<BandWorker>) -> Pool {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                frame: None,
                busy: 0,
                panicked: false,
                stop: false,
            }),
            start: Condvar::new(),
            done: Condvar::new(),
        });
        let threads = workers
            .into_iter()
            .enumerate()
            .map(|(i, worker)| {
                let shared = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("stereo-{i}"))
                    .spawn(move || work(&shared, worker))
                    .expect("cannot start a stereo worker thread")
            })
            .collect();
        Pool { shared, threads }
    }

    /// Run every worker on this frame while `own` matches its band on the
    /// calling thread; returns when all are done. `out` is the full output
    /// image; each worker writes only its band's rows.
    pub fn run(&self, left: &[u8], right: &[u8], out: &mut [u16], own: &mut BandWorker) {
        assert!(left.len() == out.len() && right.len() == out.len());
        let frame = Frame {
            left: left.as_ptr(),
            right: right.as_ptr(),
            pixels: out.len(),
            out: out.as_mut_ptr(),
        };
        if !self.threads.is_empty() {
            let mut st = self.shared.lock();
            st.frame = Some(frame);
            st.generation += 1;
            st.busy = self.threads.len();
            drop(st);
            self.shared.start.notify_all();
        }
        // Waits for the workers even if `own` panics: they write into `out`.
        let wait = WaitForWorkers(&self.shared);
        // SAFETY: `out` is borrowed mutably for this whole call and only
        // used through `frame.out`; the bands' rows are disjoint.
        let mine = unsafe { own.rows_of(frame.out, frame.pixels) };
        own.run(left, right, mine);
        drop(wait);
        let mut st = self.shared.lock();
        st.frame = None;
        if std::mem::take(&mut st.panicked) {
            drop(st);
            panic!("a stereo worker thread panicked");
        }
    }
}

struct WaitForWorkers<'a>(&'a Shared);

impl Drop for WaitForWorkers<'_> {
    fn drop(&mut self) {
        let mut st = self.0.lock();
        while st.busy > 0 {
            st = self.0.done.wait(st).unwrap_or_else(|e| e.into_inner());
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.start.notify_all();
        for t in self.threads.drain(..) {
            // A worker that panicked has already reported it in `run`.
            let _ = t.join();
        }
    }
}

fn work(shared: &Shared, mut worker: BandWorker) {
    let mut seen = 0;
    loop {
        let frame = {
            let mut st = shared.lock();
            while st.generation == seen && !st.stop {
                st = shared.start.wait(st).unwrap_or_else(|e| e.into_inner());
            }
            if st.stop {
                return;
            }
            seen = st.generation;
            st.frame.expect("a new generation comes with a frame")
        };
        let ok = catch_unwind(AssertUnwindSafe(|| {
            // SAFETY: `Pool::run` keeps the borrows behind these pointers
            // alive until this worker reports below; the output rows of this
            // worker's band are written by nobody else (see `Frame`).
            let (left, right, out) = unsafe {
                (
                    std::slice::from_raw_parts(frame.left, frame.pixels),
                    std::slice::from_raw_parts(frame.right, frame.pixels),
                    worker.rows_of(frame.out, frame.pixels),
                )
            };
            worker.run(left, right, out);
        }))
        .is_ok();
        let mut st = shared.lock();
        st.busy -= 1;
        st.panicked |= !ok;
        if st.busy == 0 {
            shared.done.notify_all();
        }
    }
}
