//! `--slurm --wait`: polls the array's tasks and the merge job (scontrol:
//! no accounting daemon needed), shows the runs finished so far (rows in the
//! shard summaries), and fails naming the log of a task that failed.

use crate::sweep::merge;
use crate::sweep::slurm::Jobs;
use anyhow::bail;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// One job record of `scontrol show job -o`.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    /// The array task index (None: not an array task, or pending ones grouped).
    pub task: Option<usize>,
    /// JobState, e.g. PENDING, RUNNING, COMPLETED, FAILED.
    pub state: String,
    /// ExitCode, e.g. `1:0`.
    pub exit_code: String,
}

/// Parses `scontrol show job -o` output: one record a line.
pub fn parse_records(text: &str) -> Vec<JobRecord> {
    text.lines()
        .filter(|l| l.contains("JobState="))
        .map(|line| {
            let field = |key: &str| {
                line.split_whitespace().find_map(|w| w.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
            };
            JobRecord {
                task: field("ArrayTaskId").and_then(|v| v.parse().ok()),
                state: field("JobState").unwrap_or("").to_owned(),
                exit_code: field("ExitCode").unwrap_or("").to_owned(),
            }
        })
        .collect()
}

/// States a job does not come back from with a result.
fn failed(state: &str) -> bool {
    matches!(
        state,
        "FAILED"
            | "CANCELLED"
            | "TIMEOUT"
            | "NODE_FAIL"
            | "OUT_OF_MEMORY"
            | "PREEMPTED"
            | "BOOT_FAIL"
            | "DEADLINE"
    )
}

/// The job's records, or None when Slurm no longer knows it.
fn records(job: u64) -> anyhow::Result<Option<Vec<JobRecord>>> {
    let out = Command::new("scontrol")
        .args(["show", "job", "-o", &job.to_string()])
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run scontrol (Slurm's client commands): {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        if err.contains("Invalid job id") {
            return Ok(None);
        }
        bail!("scontrol show job {job}: {}", err.trim());
    }
    Ok(Some(parse_records(&String::from_utf8_lossy(&out.stdout))))
}

/// The last lines of a log, for an error message.
fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].iter().map(|l| format!("    {l}\n")).collect()
}

/// The first failed array task, as an error naming its log.
fn failed_task(dir: &Path, array: &[JobRecord]) -> Option<anyhow::Error> {
    let r = array.iter().find(|r| failed(&r.state) && r.task.is_some())?;
    let i = r.task.unwrap_or_default();
    let log = dir.join("slurm").join(format!("task-{i}.log"));
    Some(anyhow::anyhow!(
        "array task {i} {} (exit code {}): see {}; its last lines:\n{}",
        r.state,
        r.exit_code,
        log.display(),
        tail(&log, 8)
    ))
}

/// Blocks until the merge job is done; errors when a task or the merge fails.
pub fn wait(dir: &Path, runs: usize, jobs: &Jobs, quiet: bool) -> anyhow::Result<()> {
    let multi = crate::progress::multi(quiet);
    let bar = crate::progress::count_bar(&multi, runs);
    let result = loop {
        if let Some(b) = &bar {
            b.set_position(merge::runs_done(dir) as u64);
        }
        let array = records(jobs.array_job)?.unwrap_or_default();
        if let Some(e) = failed_task(dir, &array) {
            let _ = Command::new("scancel").arg(jobs.merge_job.to_string()).output();
            break Err(e);
        }
        let merge_log = dir.join("slurm").join("merge.log");
        let merge_state = records(jobs.merge_job)?.and_then(|r| r.first().cloned());
        match merge_state {
            Some(r) if r.state == "COMPLETED" => break Ok(()),
            Some(r) if failed(&r.state) => {
                // The task's failure may have come between the two queries.
                let array = records(jobs.array_job)?.unwrap_or_default();
                break Err(failed_task(dir, &array).unwrap_or_else(|| {
                    anyhow::anyhow!(
                        "the merge job {} {} (exit code {}): see {}; its last lines:\n{}",
                        jobs.merge_job,
                        r.state,
                        r.exit_code,
                        merge_log.display(),
                        tail(&merge_log, 8)
                    )
                }));
            }
            Some(_) => {}
            None if dir.join("summary.csv").exists() => break Ok(()),
            None => {
                bail!("Slurm no longer knows the merge job {} and there is no summary.csv", jobs.merge_job)
            }
        }
        std::thread::sleep(Duration::from_millis(250));
    };
    if let Some(b) = &bar {
        b.set_position(merge::runs_done(dir) as u64);
        b.finish_and_clear();
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_give_each_tasks_state_and_exit_code() {
        let text = "JobId=7 ArrayJobId=5 ArrayTaskId=2 JobName=twin-s JobState=FAILED Reason=NonZeroExitCode Dependency=(null) ExitCode=1:0\n\
                    JobId=5 ArrayJobId=5 ArrayTaskId=3%2 JobState=PENDING Reason=JobArrayTaskLimit ExitCode=0:0\n";
        let r = parse_records(text);
        assert_eq!(r.len(), 2);
        assert_eq!(r[0], JobRecord { task: Some(2), state: "FAILED".into(), exit_code: "1:0".into() });
        assert_eq!((r[1].task, r[1].state.as_str()), (None, "PENDING"));
        let e = failed_task(Path::new("/d"), &r).expect("task 2 failed").to_string();
        assert!(e.starts_with("array task 2 FAILED (exit code 1:0): see /d/slurm/task-2.log"), "{e}");
    }
}
