//! A fixed-capacity FIFO of timed values: the dead time between a command's arrival and its
//! effect, and the fake VPU's capture-to-send latency. No allocation after construction.

/// Values waiting until their due time, oldest first.
#[derive(Debug, Clone)]
pub struct DelayLine<T: Clone> {
    items: Vec<(f64, T)>,
    head: usize,
    len: usize,
}

impl<T: Clone> DelayLine<T> {
    /// A line that holds up to `capacity` values (at least 1).
    pub fn with_capacity(capacity: usize, fill: T) -> Self {
        DelayLine {
            items: vec![(0.0, fill); capacity.max(1)],
            head: 0,
            len: 0,
        }
    }

    /// Queue `value`, due at `due`. When full, the oldest value is dropped and returned: the
    /// caller decides whether that matters (a newer command supersedes an older one anyway).
    pub fn push(&mut self, due: f64, value: T) -> Option<T> {
        let cap = self.items.len();
        let mut dropped = None;
        if self.len == cap {
            dropped = Some(self.items[self.head].1.clone());
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        self.items[(self.head + self.len) % cap] = (due, value);
        self.len += 1;
        dropped
    }

    /// The oldest value if it is due at or before `now`.
    pub fn pop_due(&mut self, now: f64) -> Option<(f64, T)> {
        if self.len == 0 || self.items[self.head].0 > now {
            return None;
        }
        let item = self.items[self.head].clone();
        self.head = (self.head + 1) % self.items.len();
        self.len -= 1;
        Some(item)
    }

    /// Due time of the oldest value.
    pub fn next_due(&self) -> Option<f64> {
        (self.len > 0).then(|| self.items[self.head].0)
    }

    /// Number of values waiting.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing waits.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forget everything.
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_come_out_in_order_when_due() {
        let mut d = DelayLine::with_capacity(3, 0);
        assert!(d.push(0.1, 1).is_none());
        assert!(d.push(0.2, 2).is_none());
        assert_eq!(d.pop_due(0.05), None);
        assert_eq!(d.pop_due(0.1), Some((0.1, 1)));
        assert_eq!(d.next_due(), Some(0.2));
        assert!(d.push(0.3, 3).is_none());
        assert!(d.push(0.4, 4).is_none());
        // Full: the oldest (2) is dropped.
        assert_eq!(d.push(0.5, 5), Some(2));
        assert_eq!(d.pop_due(1.0), Some((0.3, 3)));
        assert_eq!(d.len(), 2);
    }
}
