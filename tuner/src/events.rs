//! A bounded event queue the sans-IO experiments (relay, RLS) share: no allocation per tick.

/// A small fixed-capacity FIFO of events (no allocation per tick).
#[derive(Debug, Clone)]
pub(crate) struct EventQueue<T> {
    buf: [Option<T>; 8],
    head: usize,
    len: usize,
}

impl<T> EventQueue<T> {
    pub(crate) fn new() -> Self {
        EventQueue {
            buf: Default::default(),
            head: 0,
            len: 0,
        }
    }

    /// Push; when full the oldest event is dropped (callers poll every tick).
    pub(crate) fn push(&mut self, ev: T) {
        if self.len == self.buf.len() {
            self.pop();
        }
        let idx = (self.head + self.len) % self.buf.len();
        self.buf[idx] = Some(ev);
        self.len += 1;
    }

    pub(crate) fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let ev = self.buf[self.head].take();
        self.head = (self.head + 1) % self.buf.len();
        self.len -= 1;
        ev
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_queue_is_fifo_and_bounded() {
        let mut q = EventQueue::new();
        for i in 0..10 {
            q.push(i);
        }
        assert_eq!(q.pop(), Some(2));
        let mut rest = 0;
        while q.pop().is_some() {
            rest += 1;
        }
        assert_eq!(rest, 7);
    }
}
