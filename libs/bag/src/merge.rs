//! Several bags read as one stream in log-time order (what offline node runs consume).

use std::path::PathBuf;

use crate::{BagError, BagMessage, BagReader};

/// Merges bags by `log_time` (ties keep the order of the inputs). Each bag is streamed;
/// one message per bag is held. Assumes each bag is in log-time order, as recorders write.
#[derive(Debug)]
pub struct MergedReader {
    readers: Vec<BagReader>,
    heads: Vec<Option<BagMessage>>,
    error: Option<BagError>,
    done: bool,
}

impl MergedReader {
    pub fn open(paths: &[PathBuf]) -> Result<Self, BagError> {
        let mut readers = Vec::with_capacity(paths.len());
        for p in paths {
            readers.push(BagReader::open(p)?);
        }
        let mut merged = Self {
            heads: (0..readers.len()).map(|_| None).collect(),
            readers,
            error: None,
            done: false,
        };
        for i in 0..merged.readers.len() {
            merged.refill(i);
        }
        Ok(merged)
    }

    fn refill(&mut self, i: usize) {
        match self.readers[i].next() {
            Some(Ok(m)) => self.heads[i] = Some(m),
            Some(Err(e)) => {
                self.heads[i] = None;
                if self.error.is_none() {
                    self.error = Some(e);
                }
            }
            None => self.heads[i] = None,
        }
    }
}

impl Iterator for MergedReader {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        // Damage in any input ends the stream there: continuing would silently drop that
        // input's remaining messages from the merge.
        if let Some(e) = self.error.take() {
            self.done = true;
            return Some(Err(e));
        }
        let best = self
            .heads
            .iter()
            .enumerate()
            .filter_map(|(i, h)| h.as_ref().map(|m| (m.log_time, i)))
            .min()?;
        let msg = self.heads[best.1].take();
        self.refill(best.1);
        msg.map(Ok)
    }
}
