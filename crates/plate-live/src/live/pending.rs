//! Commands waiting for the frame they precede: a command is handed to the
//! pipeline just before the first frame that is not before it, so that
//! frames and commands stay in time order.

use crate::pipeline::Event;
use crate::{LiveError, Pipeline};
use plate_model::N_PATCHES;
use std::collections::VecDeque;

/// Commands waiting for the frame they precede.
#[derive(Debug, Default)]
pub(super) struct PendingCommands {
    /// (camera time, or None when no frame had come yet; counts, or None
    /// for "the commands are unknown from here", see [`WATCHDOG_PERIOD_S`](crate::session::WATCHDOG_PERIOD_S)).
    queue: VecDeque<(Option<f64>, Option<[i16; N_PATCHES]>)>,
}

impl PendingCommands {
    pub(super) fn push(&mut self, t_s: Option<f64>, counts: [i16; N_PATCHES]) {
        if t_s.is_none() {
            // Before the first frame only the last one matters.
            self.queue.retain(|(t, _)| t.is_some());
        }
        self.queue.push_back((t_s, Some(counts)));
    }

    /// The commands are unknown from `t_s` until the next one.
    pub(super) fn push_unknown(&mut self, t_s: f64) {
        self.queue.push_back((Some(t_s), None));
    }

    /// The rig answered before its watchdog could fire: nothing was unknown.
    pub(super) fn cancel_unknown(&mut self) {
        self.queue.retain(|(_, c)| c.is_some());
    }

    /// Hands every command due by `t_s` to the pipeline (an undated one at `t_s`).
    pub(super) fn release(&mut self, t_s: f64, pipe: &mut Pipeline) -> Result<(), LiveError> {
        while let Some(&(t, counts)) = self.queue.front() {
            match t {
                Some(t) if t > t_s => break,
                _ => {
                    self.queue.pop_front();
                    let t = t.unwrap_or(t_s).min(t_s);
                    match counts {
                        Some(counts) => {
                            pipe.handle(Event::Command { t_s: t, counts })?;
                        }
                        None => pipe.commands_unknown(t),
                    }
                }
            }
        }
        Ok(())
    }
}
