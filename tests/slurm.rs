//! The cluster workflow on a real Slurm (docs/sweeps.md). A one-node
//! cluster on localhost (munged, slurmctld, slurmd, a `slurm.conf` written
//! here) runs the guide's own job-array script on a small grid; one task is
//! cancelled mid-run, `merge` must then name the missing points, the task is
//! resubmitted and resumes, and the merged sweep must be byte-identical to
//! the unsharded run. Slurm comes from Debian's `slurm-wlm` and `munge`
//! (`tests/slurm/install.sh`, also run by `.ci/run`); if they cannot be
//! installed the test fails saying so. Every daemon it starts it stops, by
//! PID.

mod common;

use common::{free_port, piezostep, sh_blocks};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Shards (array tasks) and grid points: 3 × 6 stage points of the 3-D
/// engine, about half a second each, so a cancelled task is caught with
/// points still to do.
const SHARDS: usize = 3;
const GRID: &str = "--vary drive.phase=0:1:18 --engine 3d --set engine.poincare=false";
const POINTS_PER_SHARD: usize = 6;
/// Longest wait for any one cluster state, s.
const WAIT_S: u64 = 300;

/// The daemons of a one-node cluster, started in the foreground as
/// children so their PIDs are known; stopped on drop.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        let state = dir.join("state");
        let spool = dir.join("spool");
        std::fs::create_dir_all(&state).unwrap();
        std::fs::create_dir_all(&spool).unwrap();
        let key = dir.join("munge.key");
        write_private(&key, &random_bytes(1024));
        let socket = dir.join("munge.socket");
        let (ctld_port, d_port) = (free_port(), free_port());
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let conf = dir.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=piezostep\n\
                 SlurmctldHost=localhost\n\
                 SlurmctldPort={ctld_port}\n\
                 SlurmdPort={d_port}\n\
                 AuthType=auth/munge\n\
                 CredType=cred/munge\n\
                 AuthInfo=socket={socket}\n\
                 SlurmUser=root\n\
                 SlurmdUser=root\n\
                 StateSaveLocation={state}\n\
                 SlurmdSpoolDir={spool}\n\
                 SlurmctldPidFile={dir}/slurmctld.pid\n\
                 SlurmdPidFile={dir}/slurmd.pid\n\
                 SlurmctldLogFile={dir}/slurmctld.log\n\
                 SlurmdLogFile={dir}/slurmd.log\n\
                 ProctrackType=proctrack/linuxproc\n\
                 TaskPlugin=task/none\n\
                 JobAcctGatherType=jobacct_gather/none\n\
                 AccountingStorageType=accounting_storage/none\n\
                 MpiDefault=none\n\
                 SchedulerType=sched/builtin\n\
                 SelectType=select/cons_tres\n\
                 SelectTypeParameters=CR_CPU\n\
                 ReturnToService=2\n\
                 NodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} State=UNKNOWN\n\
                 PartitionName=test Nodes=localhost Default=YES MaxTime=INFINITE State=UP\n",
                socket = socket.display(),
                state = state.display(),
                spool = spool.display(),
                dir = dir.display(),
            ),
        )
        .unwrap();
        let mut cluster = Cluster {
            dir: dir.to_path_buf(),
            conf: conf.clone(),
            daemons: Vec::new(),
        };
        let mut munged = Command::new("munged");
        munged
            .args(["--foreground", "--force", "--socket"])
            .arg(&socket)
            .arg("--key-file")
            .arg(&key)
            .arg("--pid-file")
            .arg(dir.join("munged.pid"))
            .arg("--log-file")
            .arg(dir.join("munged.log"))
            .arg("--seed-file")
            .arg(dir.join("munge.seed"));
        cluster.spawn("munged", &mut munged);
        cluster.wait_for("the munge socket", || socket.exists());
        let conf_arg = conf.display().to_string();
        cluster.spawn(
            "slurmctld",
            Command::new("slurmctld").args(["-D", "-i", "-f", &conf_arg]),
        );
        cluster.spawn(
            "slurmd",
            Command::new("slurmd").args(["-D", "-N", "localhost", "-f", &conf_arg]),
        );
        cluster.wait_for("the node to be idle", || {
            let o = cluster.client("sinfo", &["-h", "-o", "%t"]);
            String::from_utf8_lossy(&o.stdout).trim() == "idle"
        });
        cluster
    }

    fn spawn(&mut self, name: &'static str, cmd: &mut Command) {
        let log = std::fs::File::create(self.dir.join(format!("{name}.stderr"))).unwrap();
        let child = cmd
            .env("SLURM_CONF", &self.conf)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        self.daemons.push((name, child));
    }

    /// Run a Slurm client command against this cluster.
    fn client(&self, program: &str, args: &[&str]) -> Output {
        Command::new(program)
            .args(args)
            .env("SLURM_CONF", &self.conf)
            .output()
            .unwrap_or_else(|e| panic!("cannot run {program}: {e}"))
    }

    /// Poll `ready` every 0.1 s for up to WAIT_S; on timeout, fail with the
    /// daemons' logs.
    fn wait_for(&self, what: &str, mut ready: impl FnMut() -> bool) {
        let start = Instant::now();
        while !ready() {
            if start.elapsed() > Duration::from_secs(WAIT_S) {
                panic!(
                    "timed out after {WAIT_S} s waiting for {what}\n{}",
                    self.logs()
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for name in [
            "munged.log",
            "slurmctld.log",
            "slurmd.log",
            "slurmctld.stderr",
            "slurmd.stderr",
        ] {
            let text = std::fs::read_to_string(self.dir.join(name)).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(15).collect();
            s += &format!("--- {name} (last lines)\n");
            for l in tail.iter().rev() {
                s += l;
                s.push('\n');
            }
        }
        s
    }

    /// Submit `script` as an array job; returns the job id.
    fn sbatch(&self, script: &Path, array: &str, env: &[(&str, String)]) -> String {
        let mut cmd = Command::new("sbatch");
        cmd.args(["--parsable", "--array", array, "--cpus-per-task=1"])
            .arg("--chdir")
            .arg(&self.dir)
            .arg("--output")
            .arg(self.dir.join("slurm-%A_%a.out"))
            .arg(script)
            .env("SLURM_CONF", &self.conf);
        for (k, v) in env {
            cmd.env(k, v);
        }
        let o = cmd.output().expect("sbatch runs");
        assert!(
            o.status.success(),
            "sbatch failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout)
            .trim()
            .split(';')
            .next()
            .unwrap()
            .to_string()
    }

    /// Wait until no task of `job` is pending or running.
    fn wait_done(&self, job: &str) {
        self.wait_for(&format!("job {job} to finish"), || {
            let o = self.client("squeue", &["-h", "-j", job, "-o", "%i %t"]);
            String::from_utf8_lossy(&o.stdout).trim().is_empty()
        });
    }

    /// Slurm's state of one array task (`JobState=…` of `scontrol show job`).
    fn task_state(&self, job: &str, task: usize) -> String {
        let o = self.client("scontrol", &["show", "job", &format!("{job}_{task}")]);
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        text.split_whitespace()
            .find_map(|w| w.strip_prefix("JobState="))
            .unwrap_or("UNKNOWN")
            .to_string()
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = self.client("scancel", &["--user", "root"]);
        // Stop in reverse order of start: slurmd, slurmctld, munged.
        for (name, child) in self.daemons.iter_mut().rev() {
            let pid = child.id().to_string();
            let _ = Command::new("kill").args(["-TERM", &pid]).status();
            let start = Instant::now();
            loop {
                if let Ok(Some(_)) = child.try_wait() {
                    break;
                }
                if start.elapsed() > Duration::from_secs(10) {
                    eprintln!("{name} (pid {pid}) ignored SIGTERM; killing it");
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

/// Make sure Slurm and munge are installed, installing them if need be.
fn ensure_slurm() {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/slurm/install.sh");
    let o = Command::new("bash")
        .arg(&script)
        .output()
        .expect("bash runs");
    assert!(
        o.status.success(),
        "Slurm is not installed and could not be installed by {}:\n{}",
        script.display(),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn random_bytes(n: usize) -> Vec<u8> {
    use std::io::Read;
    let mut buf = vec![0u8; n];
    std::fs::File::open("/dev/urandom")
        .unwrap()
        .read_exact(&mut buf)
        .unwrap();
    buf
}

/// Write a file readable by its owner only (munged refuses anything else).
fn write_private(path: &Path, bytes: &[u8]) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(path, bytes).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
}

/// The job-array script of docs/sweeps.md: the `sh` block with `#SBATCH`.
fn guide_script() -> String {
    let guide = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/sweeps.md");
    let text = std::fs::read_to_string(&guide).unwrap();
    sh_blocks(&text)
        .into_iter()
        .find(|b| b.contains("#SBATCH"))
        .unwrap_or_else(|| panic!("{} has no sh block with #SBATCH", guide.display()))
}

/// Data rows of a sweep CSV (0 when it does not exist yet).
fn rows(csv: &Path) -> usize {
    std::fs::read_to_string(csv).map_or(0, |t| t.lines().count().saturating_sub(1))
}

#[test]
fn the_guides_job_array_runs_on_slurm_resumes_a_cancelled_task_and_merges_to_the_unsharded_sweep() {
    ensure_slurm();
    let root = tempfile::tempdir().unwrap();
    let cluster = Cluster::start(&root.path().join("cluster"));
    let script = root.path().join("sweep.sh");
    std::fs::write(&script, guide_script()).unwrap();

    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/stage.toml");
    let out = root.path().join("sweeps");
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_piezostep")).parent().unwrap();
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let env = [
        ("SCENE", scene.display().to_string()),
        ("GRID", GRID.to_string()),
        ("OUT", out.display().to_string()),
        ("SHARDS", SHARDS.to_string()),
        ("PATH", path),
    ];

    let job = cluster.sbatch(&script, &format!("1-{SHARDS}"), &env);
    // Cancel task 2 once it has finished a point but not all of them.
    let csv2 = out.join("shard_2/sweep.csv");
    cluster.wait_for("task 2's first finished point", || rows(&csv2) >= 1);
    let o = cluster.client("scancel", &[&format!("{job}_2")]);
    assert!(
        o.status.success(),
        "scancel: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    cluster.wait_done(&job);
    let done_before_resume = rows(&csv2);
    assert!(
        done_before_resume < POINTS_PER_SHARD,
        "task 2 finished all {POINTS_PER_SHARD} points before scancel reached it: \
         the grid is too small to test a cancellation"
    );
    assert_eq!(cluster.task_state(&job, 2), "CANCELLED");
    for task in [1, 3] {
        assert_eq!(
            cluster.task_state(&job, task),
            "COMPLETED",
            "task {task}\n{}",
            cluster.logs()
        );
    }

    let shards: Vec<String> = (1..=SHARDS)
        .map(|i| out.join(format!("shard_{i}")).display().to_string())
        .collect();
    let merged = out.join("all").display().to_string();
    let merge = |dest: &str| {
        let mut args = vec!["merge"];
        args.extend(shards.iter().map(String::as_str));
        args.extend(["--out", dest]);
        piezostep(&args)
    };
    let o = merge(&merged);
    assert_eq!(
        o.status.code(),
        Some(2),
        "merge of an incomplete shard must fail"
    );
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("points missing"),
        "merge names the missing points: {}",
        String::from_utf8_lossy(&o.stderr)
    );

    // Resubmitting the cancelled task resumes it.
    let again = cluster.sbatch(&script, "2", &env);
    cluster.wait_done(&again);
    assert_eq!(
        cluster.task_state(&again, 2),
        "COMPLETED",
        "{}",
        cluster.logs()
    );
    assert_eq!(rows(&csv2), POINTS_PER_SHARD);
    let log = std::fs::read_to_string(root.path().join(format!("cluster/slurm-{again}_2.out")))
        .unwrap_or_default();
    assert!(
        log.contains(&format!("resumed {done_before_resume},")),
        "the resubmitted task keeps the {done_before_resume} rows finished before scancel:\n{log}"
    );
    let o = merge(&merged);
    assert!(
        o.status.success(),
        "merge: {}",
        String::from_utf8_lossy(&o.stderr)
    );

    // The unsharded sweep, run directly.
    let whole = out.join("whole").display().to_string();
    let scene_arg = scene.display().to_string();
    let mut args = vec![
        "sweep",
        scene_arg.as_str(),
        "--quiet",
        "--out",
        whole.as_str(),
    ];
    args.extend(GRID.split_whitespace());
    let o = piezostep(&args);
    assert!(
        o.status.success(),
        "sweep: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for file in ["sweep.csv", "sweep.json"] {
        let a = std::fs::read(Path::new(&merged).join(file)).unwrap();
        let b = std::fs::read(Path::new(&whole).join(file)).unwrap();
        assert!(a == b, "merged {file} differs from the unsharded run's");
    }
}
