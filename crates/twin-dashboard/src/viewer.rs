//! One viewer's outgoing queue: bounded, dropping the oldest frame message
//! when full, so a slow or stalled browser gets fewer frames and nothing
//! else waits for it.

use axum::body::Bytes;
use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use tokio::sync::Notify;

/// Messages a viewer's queue holds at most.
pub const VIEWER_QUEUE: usize = 64;

/// A message for a viewer.
#[derive(Debug, Clone)]
pub enum Out {
    /// JSON text; `droppable` for per-frame data (alarms and the greeting are kept).
    Text {
        /// The JSON.
        json: String,
        /// Whether an overflow may drop it.
        droppable: bool,
    },
    /// A frame image (always droppable).
    Image(Bytes),
}

impl Out {
    fn droppable(&self) -> bool {
        match self {
            Out::Text { droppable, .. } => *droppable,
            Out::Image(_) => true,
        }
    }
}

/// The queue between the hub thread and one WebSocket task.
#[derive(Debug, Default)]
pub struct ViewerQueue {
    queue: Mutex<VecDeque<Out>>,
    /// Woken on every push and on close.
    pub notify: Notify,
    dropped: AtomicU64,
    closed: AtomicBool,
}

impl ViewerQueue {
    /// Appends `m`; when the queue is full the oldest droppable message (or,
    /// with none, the oldest) goes. Never blocks beyond the queue's lock.
    pub fn push(&self, m: Out) {
        {
            let mut q = self.queue.lock().unwrap_or_else(|e| e.into_inner());
            if q.len() >= VIEWER_QUEUE {
                let i = q.iter().position(Out::droppable).unwrap_or(0);
                q.remove(i);
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
            q.push_back(m);
        }
        self.notify.notify_one();
    }

    /// The next message, if any.
    pub fn pop(&self) -> Option<Out> {
        self.queue.lock().unwrap_or_else(|e| e.into_inner()).pop_front()
    }

    /// Messages dropped for this viewer so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Messages waiting.
    pub fn len(&self) -> usize {
        self.queue.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Whether none is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Marks the viewer gone (its task ended): the hub forgets it.
    pub fn close(&self) {
        self.closed.store(true, Ordering::Relaxed);
        self.notify.notify_one();
    }

    /// Whether the viewer is gone.
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(s: &str, droppable: bool) -> Out {
        Out::Text { json: s.into(), droppable }
    }

    #[test]
    fn a_full_queue_drops_the_oldest_frame_and_keeps_alarms() {
        let q = ViewerQueue::default();
        q.push(text("alarm", false));
        for i in 0..VIEWER_QUEUE + 10 {
            q.push(text(&format!("frame {i}"), true));
        }
        assert_eq!(q.len(), VIEWER_QUEUE);
        assert_eq!(q.dropped(), 11);
        let first = q.pop();
        assert!(matches!(first, Some(Out::Text { ref json, .. }) if json == "alarm"), "{first:?}");
        let second = q.pop();
        // Frames 0..=10 went: the oldest kept is frame 11.
        assert!(matches!(second, Some(Out::Text { ref json, .. }) if json == "frame 11"), "{second:?}");
    }
}
