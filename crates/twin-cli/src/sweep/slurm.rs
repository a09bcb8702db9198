//! `twin sweep FILE --slurm -o DIR`: the sweep as one Slurm job array (task i
//! runs shard i+1 of N into DIR) and a merge job that waits for it
//! (`--dependency=afterok`). The batch scripts come from pure functions of a
//! [`BatchSpec`] (golden-tested); they, the job ids and the task logs stay in
//! DIR/slurm/ so that a user can read what ran.

use crate::cli::SweepArgs;
use crate::sweep::{Plan, merge, slurm_wait, summary};
use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Everything the two batch scripts depend on.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchSpec {
    /// The sweep's name (job names `twin-<name>`, `twin-<name>-merge`).
    pub name: String,
    /// The twin binary the tasks run (absolute: the one that submitted).
    pub twin: PathBuf,
    /// The sweep file (absolute).
    pub sweep: PathBuf,
    /// The output directory (absolute).
    pub dir: PathBuf,
    /// Shards of the sweep (N in `--shard I/N`).
    pub tasks: usize,
    /// Array indices to submit (0-based; all of 0..N, or those a resume redoes).
    pub indices: Vec<usize>,
    /// At most this many tasks at once.
    pub max_parallel: Option<usize>,
    /// `--partition`, `--time`, `--mem`.
    pub partition: Option<String>,
    /// Time limit per task.
    pub time: Option<String>,
    /// Memory per task.
    pub mem: Option<String>,
    /// CPUs per task (the task's `--jobs`).
    pub cpus_per_task: usize,
    /// Passed through to sbatch, one `#SBATCH` line each.
    pub extra: Vec<String>,
}

/// `0-3`, `1,4-6`: Slurm's array index list, contiguous runs as ranges.
pub fn array_ranges(indices: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let mut j = i;
        while j + 1 < indices.len() && indices[j + 1] == indices[j] + 1 {
            j += 1;
        }
        parts.push(if i == j { indices[i].to_string() } else { format!("{}-{}", indices[i], indices[j]) });
        i = j + 1;
    }
    parts.join(",")
}

/// A word for the shell, single-quoted when it needs to be.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c)) {
        s.to_owned()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn common_lines(spec: &BatchSpec, out: &mut String) {
    for (opt, v) in [("partition", &spec.partition), ("time", &spec.time), ("mem", &spec.mem)] {
        if let Some(v) = v {
            out.push_str(&format!("#SBATCH --{opt}={v}\n"));
        }
    }
    for a in &spec.extra {
        out.push_str(&format!("#SBATCH {a}\n"));
    }
}

/// The array job's script: task i runs shard i+1 of N into DIR.
pub fn array_script(spec: &BatchSpec) -> String {
    let slurm_dir = spec.dir.join("slurm");
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(&format!(
        "# Sweep `{}` as a Slurm job array, written by `twin sweep --slurm`.\n\
         # Task i runs shard i+1 of {}; runs already complete in the output directory\n\
         # are kept (--resume), so a requeued or resubmitted task redoes only the rest.\n",
        spec.name, spec.tasks
    ));
    s.push_str(&format!("#SBATCH --job-name=twin-{}\n", spec.name));
    let throttle = spec.max_parallel.map_or(String::new(), |k| format!("%{k}"));
    s.push_str(&format!("#SBATCH --array={}{throttle}\n", array_ranges(&spec.indices)));
    s.push_str(&format!("#SBATCH --output={}/task-%a.log\n", slurm_dir.display()));
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", spec.cpus_per_task));
    common_lines(spec, &mut s);
    s.push_str("set -eu\n");
    s.push_str(&format!(
        "exec {} sweep {} --shard \"$((SLURM_ARRAY_TASK_ID + 1))/{}\" --jobs {} --quiet --resume {}\n",
        shell_quote(&spec.twin.display().to_string()),
        shell_quote(&spec.sweep.display().to_string()),
        spec.tasks,
        spec.cpus_per_task,
        shell_quote(&spec.dir.display().to_string())
    ));
    s
}

/// The merge job's script (submitted with `--dependency=afterok:<array>`).
pub fn merge_script(spec: &BatchSpec) -> String {
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(&format!(
        "# Merge of sweep `{}`'s shard summaries into summary.csv, written by\n\
         # `twin sweep --slurm`; runs once every array task has succeeded.\n",
        spec.name
    ));
    s.push_str(&format!("#SBATCH --job-name=twin-{}-merge\n", spec.name));
    s.push_str(&format!("#SBATCH --output={}/merge.log\n", spec.dir.join("slurm").display()));
    s.push_str("#SBATCH --cpus-per-task=1\n");
    // A failed task makes the dependency unsatisfiable: cancel, do not wait forever.
    s.push_str("#SBATCH --kill-on-invalid-dep=yes\n");
    common_lines(spec, &mut s);
    s.push_str("set -eu\n");
    s.push_str(&format!(
        "exec {} sweep merge {}\n",
        shell_quote(&spec.twin.display().to_string()),
        shell_quote(&spec.dir.display().to_string())
    ));
    s
}

/// What DIR/slurm/jobs.toml records of the last submission.
#[derive(Debug, Serialize, Deserialize)]
pub struct Jobs {
    /// Shards (N).
    pub tasks: usize,
    /// Array indices submitted.
    pub indices: Vec<usize>,
    /// The array job's id.
    pub array_job: u64,
    /// The merge job's id.
    pub merge_job: u64,
}

/// Runs sbatch on `script` with `args`, returns the job id (`--parsable`).
pub fn sbatch(script: &Path, args: &[String]) -> anyhow::Result<u64> {
    let out = Command::new("sbatch").arg("--parsable").args(args).arg(script).output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            anyhow::anyhow!(
                "sbatch not found: Slurm's client commands are not installed here \
                 (scripts/slurm-local.sh up installs and starts a one-node Slurm)"
            )
        } else {
            anyhow::anyhow!("cannot run sbatch: {e}")
        }
    })?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!(
            "sbatch rejected {} ({}): {}",
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    parse_job_id(&stdout).with_context(|| format!("sbatch {}", script.display()))
}

/// `123` or `123;cluster` (sbatch --parsable).
pub fn parse_job_id(stdout: &str) -> anyhow::Result<u64> {
    let first = stdout.trim().split(';').next().unwrap_or("");
    first.parse().map_err(|_| anyhow::anyhow!("printed `{}`, expected a job id", stdout.trim()))
}

fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    std::path::absolute(p).with_context(|| format!("{}: cannot make it absolute", p.display()))
}

/// `twin sweep FILE --slurm ...`.
pub fn submit(args: &SweepArgs, plan: &Plan) -> anyhow::Result<()> {
    let o = &args.slurm;
    if args.shard.is_some() {
        bail!("--slurm makes its own shards (--tasks N); drop --shard");
    }
    let dir = match (&args.resume, &args.output) {
        (Some(r), Some(d)) if r != d => {
            bail!("--resume {} and -o {}: give one directory", r.display(), d.display())
        }
        (Some(d), _) | (None, Some(d)) => absolute(d)?,
        (None, None) => {
            bail!("--slurm needs the output directory: -o DIR (the tasks and the merge share it)")
        }
    };
    if dir.display().to_string().contains(char::is_whitespace) {
        bail!("-o {}: Slurm's #SBATCH --output lines cannot hold a path with spaces", dir.display());
    }
    let slurm_dir = dir.join("slurm");
    std::fs::create_dir_all(&slurm_dir).with_context(|| format!("creating {}", slurm_dir.display()))?;
    let jobs_path = slurm_dir.join("jobs.toml");
    let previous: Option<Jobs> = if args.resume.is_some() && jobs_path.exists() {
        let text = std::fs::read_to_string(&jobs_path)
            .with_context(|| format!("reading {}", jobs_path.display()))?;
        Some(toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", jobs_path.display()))?)
    } else {
        None
    };
    let runs = plan.runs.len();
    let tasks = o.tasks.or(previous.as_ref().map(|p| p.tasks)).unwrap_or(runs.clamp(1, 100));
    if tasks == 0 || tasks > runs.max(1) {
        bail!("--tasks {tasks}: allowed 1 to {} (the sweep's runs)", runs.max(1));
    }
    if o.max_parallel == Some(0) || o.cpus_per_task == Some(0) {
        bail!("--max-parallel and --cpus-per-task: allowed: 1 or more");
    }
    summary::write_manifest(
        &dir,
        &summary::Manifest { name: plan.name.clone(), runs, sweep: plan.path.clone() },
    )?;
    // A resume redoes only the shards with a run not complete.
    let indices: Vec<usize> = if args.resume.is_some() {
        let mut v = Vec::new();
        for k in 1..=tasks {
            let want = (0..runs).filter(|i| i % tasks == k - 1).count();
            let have = plan.complete_rows(&dir.join(Plan::csv_name(Some((k, tasks)))))?.len();
            if have < want {
                v.push(k - 1);
            }
        }
        v
    } else {
        (0..tasks).collect()
    };
    let spec = BatchSpec {
        name: plan.name.clone(),
        twin: std::env::current_exe().context("finding the twin binary's path")?,
        sweep: absolute(&plan.path)?,
        dir: dir.clone(),
        tasks,
        indices: indices.clone(),
        max_parallel: o.max_parallel,
        partition: o.partition.clone(),
        time: o.time.clone(),
        mem: o.mem.clone(),
        cpus_per_task: o.cpus_per_task.unwrap_or(1),
        extra: o.sbatch_arg.clone(),
    };
    let (array_sh, merge_sh) = (slurm_dir.join("array.sh"), slurm_dir.join("merge.sh"));
    for (path, text) in [(&array_sh, array_script(&spec)), (&merge_sh, merge_script(&spec))] {
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
        if o.dry_run {
            outln!("==> {} <==\n{text}", path.display());
        }
    }
    if o.dry_run {
        outln!("dry run: nothing submitted; to submit by hand:");
        outln!("  sbatch --parsable {}", array_sh.display());
        outln!("  sbatch --parsable --dependency=afterok:<array job id> {}", merge_sh.display());
        return Ok(());
    }
    if let Some(p) = &previous {
        // What is left of the last submission would run twice.
        let _ = Command::new("scancel").arg(p.array_job.to_string()).arg(p.merge_job.to_string()).output();
    }
    if indices.is_empty() {
        outln!("{}: all {runs} runs complete in {}; merging", plan.name, dir.display());
        return merge::merge(&dir);
    }
    let array_job = sbatch(&array_sh, &[])?;
    let merge_job = sbatch(&merge_sh, &[format!("--dependency=afterok:{array_job}")])?;
    let jobs = Jobs { tasks, indices: indices.clone(), array_job, merge_job };
    std::fs::write(&jobs_path, toml::to_string(&jobs)?)
        .with_context(|| format!("writing {}", jobs_path.display()))?;
    outln!(
        "{}: {} of {tasks} array tasks submitted as job {array_job} (array {}), merge job {merge_job}; \
         scripts and logs in {}",
        plan.name,
        indices.len(),
        array_ranges(&indices),
        slurm_dir.display()
    );
    if o.wait {
        slurm_wait::wait(&dir, runs, &jobs, args.quiet)?;
        outln!("{}: done -> {}", plan.name, dir.join("summary.csv").display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> BatchSpec {
        BatchSpec {
            name: "sweep64".into(),
            twin: "/opt/twin/bin/twin".into(),
            sweep: "/lab/benches/sweep64.toml".into(),
            dir: "/scratch/it's/sweep64".into(),
            tasks: 4,
            indices: vec![0, 1, 2, 3],
            max_parallel: Some(2),
            partition: Some("short".into()),
            time: Some("30:00".into()),
            mem: Some("2G".into()),
            cpus_per_task: 2,
            extra: vec!["--account=lab".into(), "--qos=normal".into()],
        }
    }

    /// Compares with src/sweep/golden/NAME; TWIN_UPDATE_GOLDEN=1 rewrites it
    /// (then read the diff before committing).
    fn golden(name: &str, got: &str) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/sweep/golden").join(name);
        if std::env::var_os("TWIN_UPDATE_GOLDEN").is_some() {
            std::fs::write(&path, got).expect("write golden");
        }
        let want = std::fs::read_to_string(&path).expect("golden file");
        assert_eq!(got, want, "{} differs (TWIN_UPDATE_GOLDEN=1 to rewrite)", path.display());
    }

    #[test]
    fn the_array_script_runs_shard_i_plus_1_of_n_with_every_option() {
        golden("array.sh", &array_script(&spec()));
    }

    #[test]
    fn the_merge_script_merges_the_directory() {
        golden("merge.sh", &merge_script(&spec()));
    }

    #[test]
    fn a_resume_submits_only_the_listed_tasks_and_no_options_means_no_lines() {
        let mut s = spec();
        s.indices = vec![1, 4, 5, 6, 9];
        (s.max_parallel, s.partition, s.time, s.mem, s.extra) = (None, None, None, None, vec![]);
        s.dir = "/out/s".into();
        s.cpus_per_task = 1;
        golden("array-resume.sh", &array_script(&s));
        assert_eq!(array_ranges(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_ranges(&[2]), "2");
    }

    #[test]
    fn job_ids_are_read_from_parsable_output() {
        assert_eq!(parse_job_id("123\n").expect("id"), 123);
        assert_eq!(parse_job_id("77;cluster\n").expect("id"), 77);
        let e = parse_job_id("Submitted batch job 5").expect_err("not parsable");
        assert!(e.to_string().contains("expected a job id"), "{e}");
    }
}
