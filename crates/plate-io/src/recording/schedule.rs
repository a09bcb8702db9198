//! The zero-order hold of `/actuators` (spec, "`/actuators` group").

use plate_model::N_PATCHES;

use super::COMMAND_LIMIT_COUNTS;

/// The actuator commands of a recording as a function of time: each row
/// holds from its time until the next row's (zero-order hold); before the
/// first row all commands are 0; of several rows with the same time the
/// last one holds.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CommandSchedule {
    times_s: Vec<f64>,
    rows: Vec<[i16; N_PATCHES]>,
}

/// Why a list of rows is not a valid schedule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("command schedule row {row}: {what}")]
pub struct ScheduleError {
    /// The offending row.
    pub row: usize,
    /// What is wrong with it.
    pub what: String,
}

impl CommandSchedule {
    /// A schedule from rows in time order. Refuses times that are not finite
    /// or go backwards, commands outside -4000..=4000 and unequal lengths.
    pub fn new(times_s: Vec<f64>, rows: Vec<[i16; N_PATCHES]>) -> Result<Self, ScheduleError> {
        if times_s.len() != rows.len() {
            return Err(ScheduleError {
                row: times_s.len().min(rows.len()),
                what: format!("{} times but {} command rows", times_s.len(), rows.len()),
            });
        }
        for (i, &t) in times_s.iter().enumerate() {
            if !t.is_finite() {
                return Err(ScheduleError { row: i, what: format!("time {t} is not finite") });
            }
            if i > 0 && t < times_s[i - 1] {
                return Err(ScheduleError {
                    row: i,
                    what: format!("time {t} s is before the previous row's {} s", times_s[i - 1]),
                });
            }
        }
        for (i, r) in rows.iter().enumerate() {
            if let Some(ch) = r.iter().position(|c| c.abs() > COMMAND_LIMIT_COUNTS) {
                return Err(ScheduleError {
                    row: i,
                    what: format!("command {} on channel {ch} is outside -4000..=4000", r[ch]),
                });
            }
        }
        Ok(CommandSchedule { times_s, rows })
    }

    /// The commands in effect at time `t_s`, PWM counts per Peltier.
    /// A NaN time gives all zeros.
    pub fn at(&self, t_s: f64) -> [i16; N_PATCHES] {
        match self.times_s.partition_point(|&x| x <= t_s) {
            0 => [0; N_PATCHES],
            i => self.rows[i - 1],
        }
    }

    /// The first time strictly after `t_s` at which a row takes effect, if
    /// any (useful to step a simulation exactly onto command changes).
    pub fn next_change_after(&self, t_s: f64) -> Option<f64> {
        self.times_s.get(self.times_s.partition_point(|&x| x <= t_s)).copied()
    }

    /// The constant pieces `(start, end, commands)` of the hold that cover
    /// `[begin_s, end_s)`, in time order, each of positive length (rows
    /// before `begin_s` set the first piece's commands).
    pub fn pieces(&self, begin_s: f64, end_s: f64) -> Vec<(f64, f64, [i16; N_PATCHES])> {
        let mut out = Vec::new();
        let mut t = begin_s;
        let mut cur = [0i16; N_PATCHES];
        for (&tk, row) in self.times_s.iter().zip(&self.rows) {
            if tk > t {
                out.push((t, tk.min(end_s), cur));
                t = tk;
            }
            cur = *row;
            if t >= end_s {
                break;
            }
        }
        if t < end_s {
            out.push((t, end_s, cur));
        }
        out.retain(|p| p.1 > p.0);
        out
    }

    /// Row times, s.
    pub fn times_s(&self) -> &[f64] {
        &self.times_s
    }

    /// Command rows, PWM counts per Peltier.
    pub fn rows(&self) -> &[[i16; N_PATCHES]] {
        &self.rows
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// True if the schedule has no rows (all commands are 0 at all times).
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// The pieces agree with `at` inside each, start where asked, and skip
    /// rows superseded at the same time.
    #[test]
    fn pieces_cover_the_span_with_the_held_commands() {
        let s = CommandSchedule::new(
            vec![1.0, 5.0, 5.0, 9.0],
            vec![row(0, 100), row(1, 7), row(2, 8), row(3, 9)],
        )
        .unwrap();
        let p = s.pieces(0.0, 7.0);
        assert_eq!(p, vec![(0.0, 1.0, [0; N_PATCHES]), (1.0, 5.0, row(0, 100)), (5.0, 7.0, row(2, 8))]);
        for &(a, b, u) in &p {
            assert_eq!(s.at(0.5 * (a + b)), u);
        }
        // From inside a piece: the rows before set the commands.
        assert_eq!(s.pieces(6.0, 20.0), vec![(6.0, 9.0, row(2, 8)), (9.0, 20.0, row(3, 9))]);
        assert!(s.pieces(3.0, 3.0).is_empty());
    }

    fn row(ch: usize, v: i16) -> [i16; N_PATCHES] {
        let mut r = [0; N_PATCHES];
        r[ch] = v;
        r
    }

    #[test]
    fn zero_before_first_row_and_hold_until_next() {
        let s = CommandSchedule::new(vec![1.0, 2.0], vec![row(0, 100), row(1, -200)]).unwrap();
        assert_eq!(s.at(0.999), [0; N_PATCHES]);
        assert_eq!(s.at(1.0), row(0, 100));
        assert_eq!(s.at(1.999), row(0, 100));
        assert_eq!(s.at(2.0), row(1, -200));
        assert_eq!(s.at(1e9), row(1, -200));
        assert_eq!(s.at(f64::NAN), [0; N_PATCHES]);
        assert_eq!(s.next_change_after(1.0), Some(2.0));
        assert_eq!(s.next_change_after(2.0), None);
    }

    #[test]
    fn of_two_rows_at_the_same_time_the_later_holds() {
        let s = CommandSchedule::new(vec![1.0, 1.0, 3.0], vec![row(0, 1), row(0, 2), row(0, 3)]).unwrap();
        assert_eq!(s.at(1.0), row(0, 2));
        assert_eq!(s.at(2.5), row(0, 2));
    }

    #[test]
    fn refuses_backward_times_and_out_of_range_commands() {
        let e = CommandSchedule::new(vec![2.0, 1.0], vec![row(0, 1), row(0, 1)]).unwrap_err();
        assert_eq!(e.row, 1);
        let e = CommandSchedule::new(vec![0.0], vec![row(5, 4001)]).unwrap_err();
        assert!(e.to_string().contains("channel 5"), "{e}");
        assert!(CommandSchedule::new(vec![f64::INFINITY], vec![row(0, 0)]).is_err());
    }
}
