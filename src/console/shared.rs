//! A bounded queue whose copy is cheap: what the controller copies into every
//! snapshot (the message log, a run's trail) is held in full chunks shared by
//! every copy, and only the last, filling chunk is copied. A snapshot then
//! costs a few reference counts, not a copy of 200 messages.

use std::sync::Arc;

/// Elements per shared chunk.
const CHUNK: usize = 32;

#[derive(Clone)]
pub struct SharedDeque<T> {
    /// Full chunks, oldest first; the first has its first `skip` taken.
    chunks: std::collections::VecDeque<Arc<[T]>>,
    skip: usize,
    /// The newest elements, not yet a chunk.
    tail: Vec<T>,
    len: usize,
}

impl<T> Default for SharedDeque<T> {
    fn default() -> Self {
        SharedDeque { chunks: Default::default(), skip: 0, tail: Vec::new(), len: 0 }
    }
}

impl<T: Clone> SharedDeque<T> {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn push_back(&mut self, value: T) {
        self.tail.push(value);
        self.len += 1;
        if self.tail.len() == CHUNK {
            let full: Arc<[T]> = std::mem::take(&mut self.tail).into();
            self.chunks.push_back(full);
        }
    }

    pub fn pop_front(&mut self) -> Option<T> {
        let value = match self.chunks.front() {
            Some(first) => {
                let value = first[self.skip].clone();
                self.skip += 1;
                if self.skip == first.len() {
                    self.chunks.pop_front();
                    self.skip = 0;
                }
                value
            }
            None if !self.tail.is_empty() => self.tail.remove(0),
            None => return None,
        };
        self.len -= 1;
        Some(value)
    }

    pub fn back(&self) -> Option<&T> {
        self.tail.last().or_else(|| self.chunks.back().and_then(|c| c.last()))
    }

    /// Oldest first.
    pub fn iter(&self) -> Iter<'_, T> {
        let skip = self.skip;
        let inner = self
            .chunks
            .iter()
            .enumerate()
            .flat_map(move |(i, c)| c[if i == 0 { skip } else { 0 }..].iter())
            .chain(self.tail.iter());
        Iter { inner: Box::new(inner), left: self.len }
    }

    /// Keep the oldest `keep`.
    pub fn truncate(&mut self, keep: usize) {
        if keep >= self.len {
            return;
        }
        let kept: Vec<T> = self.iter().take(keep).cloned().collect();
        *self = Self::default();
        for v in kept {
            self.push_back(v);
        }
    }
}

/// The elements, oldest first (both ways, and of known length).
pub struct Iter<'a, T> {
    inner: Box<dyn DoubleEndedIterator<Item = &'a T> + 'a>,
    left: usize,
}

impl<'a, T> Iterator for Iter<'a, T> {
    type Item = &'a T;

    fn next(&mut self) -> Option<&'a T> {
        let next = self.inner.next()?;
        self.left -= 1;
        Some(next)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.left, Some(self.left))
    }
}

impl<T> DoubleEndedIterator for Iter<'_, T> {
    fn next_back(&mut self) -> Option<Self::Item> {
        let next = self.inner.next_back()?;
        self.left -= 1;
        Some(next)
    }
}

impl<T> ExactSizeIterator for Iter<'_, T> {}

impl<'a, T: Clone> IntoIterator for &'a SharedDeque<T> {
    type Item = &'a T;
    type IntoIter = Iter<'a, T>;

    fn into_iter(self) -> Iter<'a, T> {
        self.iter()
    }
}

impl<T: Clone + std::fmt::Debug> std::fmt::Debug for SharedDeque<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl<T: Clone + PartialEq> PartialEq for SharedDeque<T> {
    fn eq(&self, other: &Self) -> bool {
        self.len == other.len && self.iter().eq(other.iter())
    }
}

impl<T: Clone> FromIterator<T> for SharedDeque<T> {
    fn from_iter<I: IntoIterator<Item = T>>(iter: I) -> Self {
        let mut d = Self::default();
        for v in iter {
            d.push_back(v);
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::SharedDeque;
    use std::collections::VecDeque;

    /// Against `VecDeque`, through pushes and pops past several chunks.
    #[test]
    fn it_is_a_bounded_queue_like_vecdeque() {
        let (mut shared, mut plain) = (SharedDeque::new(), VecDeque::new());
        for i in 0..500 {
            if plain.len() == 200 {
                assert_eq!(shared.pop_front(), plain.pop_front());
            }
            shared.push_back(i);
            plain.push_back(i);
            if i % 37 == 0 {
                let copy = shared.clone();
                assert!(copy.iter().eq(plain.iter()), "at {i}");
            }
            assert_eq!(shared.len(), plain.len());
            assert_eq!(shared.back(), plain.back());
        }
        assert!(shared.iter().rev().eq(plain.iter().rev()));
        assert!(shared.iter().rev().take(8).rev().eq(plain.iter().rev().take(8).rev()));
        assert_eq!((&shared).into_iter().len(), plain.len());
        shared.truncate(150);
        plain.truncate(150);
        assert!(shared.iter().eq(plain.iter()));
        while let Some(v) = plain.pop_front() {
            assert_eq!(shared.pop_front(), Some(v));
        }
        assert_eq!(shared.pop_front(), None);
        assert!(shared.is_empty());
    }
}
