//! The firmware's command queue (§4): a finite buffer of indexed commands,
//! executed one at a time once started.

use std::collections::VecDeque;

/// Capacity when none is configured. The real depth is unknown (§4); 64
/// is small enough that a test can fill it.
pub const DEFAULT_CAPACITY: usize = 64;

#[derive(Clone, Debug)]
pub struct Queue<C> {
    capacity: usize,
    pending: VecDeque<(u64, C)>,
    /// Index the next accepted command gets.
    next_index: u64,
    /// Index of the last completed command.
    current_index: u64,
    started: bool,
}

impl<C> Queue<C> {
    pub fn new(capacity: usize) -> Queue<C> {
        Queue {
            capacity,
            pending: VecDeque::new(),
            next_index: 1,
            current_index: 0,
            started: false,
        }
    }

    /// Accepts a command and returns its index, or `None` when full.
    pub fn push(&mut self, cmd: C) -> Option<u64> {
        if self.pending.len() >= self.capacity {
            return None;
        }
        let index = self.next_index;
        self.next_index += 1;
        self.pending.push_back((index, cmd));
        Some(index)
    }

    /// The index of the last accepted command (0 if none yet).
    pub fn last_index(&self) -> u64 {
        self.next_index - 1
    }

    /// The next command to run, if the queue is started.
    pub fn pop_next(&mut self) -> Option<(u64, C)> {
        if self.started {
            self.pending.pop_front()
        } else {
            None
        }
    }

    /// The command that runs next.
    pub fn peek(&self) -> Option<&C> {
        self.pending.front().map(|(_, c)| c)
    }

    pub fn complete(&mut self, index: u64) {
        self.current_index = self.current_index.max(index);
    }

    pub fn current_index(&self) -> u64 {
        self.current_index
    }

    pub fn left_space(&self) -> usize {
        self.capacity - self.pending.len()
    }

    pub fn start(&mut self) {
        self.started = true;
    }

    pub fn stop(&mut self) {
        self.started = false;
    }

    /// Empties the buffer. Indices are not reused: the next command gets a
    /// higher one, as on Dobot's own virtual arm.
    pub fn clear(&mut self) {
        self.pending.clear();
    }

    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_runs_until_started() {
        let mut q = Queue::new(4);
        assert_eq!(q.push('a'), Some(1));
        assert_eq!(q.pop_next(), None);
        q.start();
        assert_eq!(q.pop_next(), Some((1, 'a')));
    }

    #[test]
    fn capacity_and_left_space() {
        let mut q = Queue::new(2);
        assert_eq!(q.left_space(), 2);
        assert_eq!(q.push(()), Some(1));
        assert_eq!(q.push(()), Some(2));
        assert_eq!(q.left_space(), 0);
        assert_eq!(q.push(()), None);
        assert_eq!(q.last_index(), 2);
    }

    #[test]
    fn clear_keeps_counting_indices() {
        let mut q = Queue::new(4);
        q.push(());
        q.push(());
        q.clear();
        assert!(q.is_empty());
        assert_eq!(q.push(()), Some(3));
    }

    #[test]
    fn current_index_is_the_last_completed() {
        let mut q = Queue::new(4);
        q.push(());
        q.push(());
        assert_eq!(q.current_index(), 0);
        q.complete(1);
        assert_eq!(q.current_index(), 1);
    }
}
