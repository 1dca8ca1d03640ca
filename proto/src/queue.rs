//! A subscriber's queue that holds at most so many payloads per sender, dropping a sender's
//! oldest when it is full: one flooding sender cannot push out another's payloads, as in a
//! shared-memory queue with overflow. The `inproc` and `zenoh` backends queue this way.

use std::collections::{HashMap, VecDeque};
use std::hash::Hash;

/// Payloads in arrival order, at most `limit` per sender.
#[derive(Clone, Debug)]
pub(crate) struct PerSender<S> {
    payloads: VecDeque<(S, Vec<u8>)>,
    /// How many of `payloads` each sender has.
    held: HashMap<S, usize>,
    limit: usize,
}

impl<S: Copy + Eq + Hash> PerSender<S> {
    /// An empty queue of at most `limit` (at least one) per sender.
    pub(crate) fn new(limit: usize) -> Self {
        Self {
            payloads: VecDeque::new(),
            held: HashMap::new(),
            limit: limit.max(1),
        }
    }

    /// Queues `payload` of `sender`; whether the sender's oldest was dropped to make room.
    pub(crate) fn push(&mut self, sender: S, payload: Vec<u8>) -> bool {
        let held = self.held.entry(sender).or_insert(0);
        let mut dropped = false;
        if *held >= self.limit
            && let Some(oldest) = self.payloads.iter().position(|(from, _)| *from == sender)
        {
            self.payloads.remove(oldest);
            *held -= 1;
            dropped = true;
        }
        *held += 1;
        self.payloads.push_back((sender, payload));
        dropped
    }

    /// Everything queued, oldest first; the queue is left empty.
    pub(crate) fn take(&mut self) -> VecDeque<(S, Vec<u8>)> {
        self.held.clear();
        std::mem::take(&mut self.payloads)
    }

    /// Drops everything queued.
    pub(crate) fn clear(&mut self) {
        self.held.clear();
        self.payloads.clear();
    }

    /// Whether nothing is queued.
    pub(crate) fn is_empty(&self) -> bool {
        self.payloads.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_sender_loses_its_own_oldest_only() {
        let mut queue = PerSender::new(2);
        assert!(!queue.push('a', vec![1]));
        assert!(!queue.push('b', vec![2]));
        assert!(!queue.push('a', vec![3]));
        assert!(queue.push('a', vec![4]), "a's third pushes out its first");
        let taken: Vec<(char, Vec<u8>)> = queue.take().into_iter().collect();
        assert_eq!(taken, [('b', vec![2]), ('a', vec![3]), ('a', vec![4])]);
        assert!(queue.is_empty());
        // Taken: every sender starts afresh.
        assert!(!queue.push('a', vec![5]) && !queue.push('a', vec![6]));
    }
}
