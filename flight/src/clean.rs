//! Locks held for a run, and the clean-up after runs whose launcher died.
//!
//! Two locks, both `flock(2)` locks on a file, so the kernel drops them when their holder dies
//! however it dies:
//! - the run directory's `flyloop.lock`, held by the launcher for the whole run: a second run
//!   into the same `--out` is refused, naming the directory and the holder;
//! - the run's namespace lock beside its iceoryx2 root path (`<temp>/flyloop-iox2/<run
//!   id>.lock`), taken before the run's first shared-memory file exists and holding the run
//!   directory's path: a run whose namespace lock is free is dead.
//!
//! [`clean_dead_runs`] (at the start of every multi-process run, and `flyloop clean`) removes
//! the shared-memory files of every dead run and finishes its run directory as incomplete. A
//! run is dead when its namespace lock is free and no live process maps its shared memory; a
//! run with files but no namespace lock (left by an older flyloop) also needs iceoryx2 to list
//! none of its nodes alive and its files to be older than a minute. A namespace lock held by a
//! process other than the launcher it names is another cleaner's: it is waited for (up to
//! [`CLEANER_WAIT`]), so that when `clean_dead_runs` returns, the dead runs it found are gone
//! or named in [`CleanReport::left`].

use anyhow::{bail, Context};
use iceoryx2::prelude::*;
use protocol::services::{Ipc, RunNamespace};
use serde_json::json;
use std::collections::BTreeSet;
use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// An exclusive `flock` on a file, released when dropped (or when the holder dies).
pub struct FileLock {
    /// The locked file: closing it releases the lock.
    _file: File,
    path: PathBuf,
    /// Remove the file when the lock is dropped.
    remove: bool,
}

impl FileLock {
    /// Takes the lock on `path` (created if missing) and writes `holder` into it (with
    /// `None`, keeps what the last holder wrote); when another process holds it, returns that
    /// process's holder text instead.
    pub fn try_take(path: &Path, holder: Option<&str>) -> anyhow::Result<Result<Self, String>> {
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .with_context(|| format!("cannot open the lock file {}", path.display()))?;
        if !try_flock(&file, path)? {
            return Ok(Err(text_of(&file)));
        }
        if let Some(holder) = holder {
            file.set_len(0)
                .and_then(|_| file.rewind())
                .and_then(|_| file.write_all(holder.as_bytes()))
                .and_then(|_| file.flush())
                .with_context(|| format!("cannot write the lock file {}", path.display()))?;
        }
        Ok(Ok(Self {
            _file: file,
            path: path.to_path_buf(),
            remove: false,
        }))
    }
}

/// Takes an exclusive `flock` on `file` without waiting: false when another holds it.
fn try_flock(file: &File, path: &Path) -> anyhow::Result<bool> {
    // SAFETY: flock on a file descriptor we own.
    let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        return Ok(false);
    }
    Err(e).with_context(|| format!("cannot lock {}", path.display()))
}

/// What a lock file says of its holder, trimmed (empty when it cannot be read).
fn text_of(mut file: &File) -> String {
    let mut text = String::new();
    let _ = file.rewind().and_then(|_| file.read_to_string(&mut text));
    text.trim().to_string()
}

impl Drop for FileLock {
    fn drop(&mut self) {
        if self.remove {
            // Unlink while still holding the lock: a cleaner that opened it before sees a free
            // lock on a file nobody will use again.
            let _ = std::fs::remove_file(&self.path);
        }
        // Closing the file (after this) releases the lock.
    }
}

fn holder_text(run_dir: &Path, run_id: Option<u64>) -> String {
    let dir = std::fs::canonicalize(run_dir).unwrap_or_else(|_| run_dir.to_path_buf());
    let started = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs();
    json!({
        "pid": std::process::id(),
        "run_dir": dir,
        "run_id": run_id.map(|i| protocol::RunId(i).to_string()),
        "started_unix_s": started,
    })
    .to_string()
}

/// The lock of a run directory: the second run into the same directory is refused.
pub fn lock_run_dir(run_dir: &Path) -> anyhow::Result<FileLock> {
    lock_folder(run_dir, protocol::rundir::LOCK, |who, lock| {
        format!(
            "{} is in use by another run ({who} holds {lock}): choose another --out",
            run_dir.display()
        )
    })
}

/// The lock of a sweep's output folder (`lock_name` in it: one per shard, so the tasks of a
/// job array share the folder): a second sweep into the same folder at once is refused, naming
/// the folder and the holder, before it writes anything.
pub fn lock_sweep_dir(out: &Path, lock_name: &str) -> anyhow::Result<FileLock> {
    lock_folder(out, lock_name, |who, lock| {
        format!(
            "{} is in use by another sweep ({who} holds {lock}): nothing was changed; wait for it, or choose another --out",
            out.display()
        )
    })
}

/// Takes the lock file `name` in `dir`, or refuses with `refusal(holder, lock path)`, the holder
/// named by the pid its lock file records.
fn lock_folder(
    dir: &Path,
    name: &str,
    refusal: impl FnOnce(&str, &str) -> String,
) -> anyhow::Result<FileLock> {
    let path = dir.join(name);
    match FileLock::try_take(&path, Some(&holder_text(dir, None)))? {
        Ok(l) => Ok(l),
        Err(holder) => {
            let who = serde_json::from_str::<serde_json::Value>(&holder)
                .ok()
                .and_then(|v| v["pid"].as_u64())
                .map(|p| format!("flyloop process {p}"))
                .unwrap_or_else(|| "another flyloop process".into());
            bail!("{}", refusal(&who, &path.display().to_string()))
        }
    }
}

fn iox_dir() -> PathBuf {
    std::env::temp_dir().join("flyloop-iox2")
}

fn namespace_lock_path(run_id: u64) -> PathBuf {
    iox_dir().join(format!("{run_id}.lock", run_id = protocol::RunId(run_id)))
}

/// The namespace lock of a run: held by its launcher while the run can have shared memory.
pub fn lock_namespace(run_id: u64, run_dir: &Path) -> anyhow::Result<FileLock> {
    std::fs::create_dir_all(iox_dir())
        .with_context(|| format!("cannot create {}", iox_dir().display()))?;
    let path = namespace_lock_path(run_id);
    let holder = holder_text(run_dir, Some(run_id));
    // A cleaner started by another run may hold a lock file for a moment while it looks at it
    // (`clean_dead_runs`): only a holder that wrote its name is another run.
    for _ in 0..UNNAMED_HOLDER_RETRIES {
        match FileLock::try_take(&path, Some(&holder))? {
            Ok(mut l) => {
                l.remove = true;
                return Ok(l);
            }
            Err(other) if other.is_empty() => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(other) => bail!(
                "run id {run_id} is in use ({other})",
                run_id = protocol::RunId(run_id)
            ),
        }
    }
    bail!(
        "run id {run_id}: its lock file {} stayed held by a process that names no run",
        path.display(),
        run_id = protocol::RunId(run_id)
    )
}

/// Tries of [`lock_namespace`] against a lock held by a cleaner, 10 ms apart.
const UNNAMED_HOLDER_RETRIES: usize = 200;

/// A lock file with no holder written younger than this belongs to a launcher between
/// creating it and locking it, not to a dead run.
const UNNAMED_LOCK_GRACE: Duration = Duration::from_secs(60);

/// How long a cleaner waits for another cleaner that holds a dead run's namespace lock (it
/// holds it while it removes the run's files and draws the run's summary and plot).
const CLEANER_WAIT: Duration = Duration::from_secs(30);

/// A dead run's namespace lock as a cleaner finds it.
enum Found {
    /// No lock file any more: the run ended, or another cleaner removed it.
    Gone,
    /// Taken by this cleaner.
    Taken(FileLock),
    /// Held by the launcher that wrote its name into it (or by one that has not written it yet).
    Launcher,
    /// Held, past [`CLEANER_WAIT`], by a process other than the launcher it names.
    Held { launcher_pid: u64 },
}

/// The start time of process `pid` in seconds since the epoch, from `/proc` (`None` when it
/// is not running, is a zombie, or `/proc` cannot tell).
fn process_start_unix_s(pid: u64) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // After the command name in parentheses: field 3 (the state) onwards.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    if fields.first() == Some(&"Z") {
        return None;
    }
    let ticks: f64 = fields.get(22 - 3)?.parse().ok()?;
    let boot: f64 = std::fs::read_to_string("/proc/stat")
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("btime "))?
        .trim()
        .parse()
        .ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| boot + ticks / hz as f64)
}

/// Whether the holder text of a held namespace lock names a live launcher: the process it
/// names runs and started before it wrote the text (not a later process given the same id).
/// A text that names no process belongs to a launcher between taking the lock and writing its
/// name. When `/proc` is not there, every holder is taken for its launcher.
fn launcher_alive(holder: &str) -> Result<(), u64> {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(holder) else {
        return Ok(());
    };
    let (Some(pid), Some(started)) = (v["pid"].as_u64(), v["started_unix_s"].as_u64()) else {
        return Ok(());
    };
    if !Path::new("/proc/self/stat").exists() {
        return Ok(());
    }
    // The start time from /proc is rounded to boot-time seconds: allow 2 s.
    match process_start_unix_s(pid) {
        Some(t) if t <= started as f64 + 2.0 => Ok(()),
        _ => Err(pid),
    }
}

/// Takes a run's namespace lock for cleaning. A lock held by its live launcher is left at
/// once; one held by another process (a cleaner: a launcher that died cannot hold it) is
/// waited for, up to [`CLEANER_WAIT`], so that a dead run is not taken for alive while another
/// cleaner removes its files. The file is opened, never created: a lock file that another
/// cleaner removed meanwhile is not made again.
fn take_for_cleaning(path: &Path) -> anyhow::Result<Found> {
    let file = match std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)
    {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Found::Gone),
        Err(e) => {
            return Err(e).with_context(|| format!("cannot open the lock file {}", path.display()))
        }
    };
    let deadline = std::time::Instant::now() + CLEANER_WAIT;
    loop {
        if try_flock(&file, path)? {
            // The cleaner that held it may have removed the file before letting go.
            use std::os::unix::fs::MetadataExt;
            let same = match (file.metadata(), std::fs::metadata(path)) {
                (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
                _ => false,
            };
            if !same {
                return Ok(Found::Gone);
            }
            return Ok(Found::Taken(FileLock {
                _file: file,
                path: path.to_path_buf(),
                remove: false,
            }));
        }
        match launcher_alive(&text_of(&file)) {
            Ok(()) => return Ok(Found::Launcher),
            Err(launcher_pid) if std::time::Instant::now() >= deadline => {
                return Ok(Found::Held { launcher_pid })
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

/// What [`clean_dead_runs`] did.
#[derive(Debug, Default)]
pub struct CleanReport {
    /// Dead runs whose files were removed, by run id.
    pub runs: Vec<String>,
    /// Files and folders removed.
    pub files: usize,
    /// Run directories finished as incomplete.
    pub finished_dirs: Vec<PathBuf>,
    /// Runs still alive (left alone).
    pub alive: usize,
    /// Dead runs that another cleaner removed while this one waited for it, by run id.
    pub cleaned_by_another: Vec<String>,
    /// Dead runs left, each with the reason.
    pub left: Vec<String>,
}

/// True when `path` was last modified longer than `age` ago (false when that cannot be told).
fn older_than(path: &Path, age: Duration) -> bool {
    std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|e| e > age)
}

fn run_id_of(name: &str) -> Option<u64> {
    let hex = name.strip_prefix("flyloop_")?.get(..16)?;
    protocol::RunId::parse(hex).ok()
}

/// Run ids that have files: `/dev/shm/flyloop_<id>_*`, root paths and namespace locks.
fn runs_with_files() -> BTreeSet<u64> {
    let mut ids = BTreeSet::new();
    if let Ok(d) = std::fs::read_dir("/dev/shm") {
        for e in d.flatten() {
            if let Some(id) = run_id_of(&e.file_name().to_string_lossy()) {
                ids.insert(id);
            }
        }
    }
    if let Ok(d) = std::fs::read_dir(iox_dir()) {
        for e in d.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            let stem = n.strip_suffix(".lock").unwrap_or(&n);
            if stem.len() == 16 {
                if let Ok(id) = protocol::RunId::parse(stem) {
                    ids.insert(id);
                }
            }
        }
    }
    ids
}

/// True when a live process has one of the run's shared-memory files mapped (its processes may
/// outlive their launcher by a moment, and a run of an older flyloop holds no lock).
fn mapped_by_a_process(ns: &RunNamespace) -> bool {
    let needle = format!("/dev/shm/{}", ns.prefix());
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return false;
    };
    procs.flatten().any(|e| {
        e.file_name()
            .to_string_lossy()
            .bytes()
            .all(|b| b.is_ascii_digit())
            && std::fs::read_to_string(e.path().join("maps")).is_ok_and(|m| m.contains(&needle))
    })
}

/// For a run without a namespace lock (left by an older flyloop): alive when iceoryx2 lists one
/// of its nodes alive, or one of its files changed within the last minute (it may be starting).
fn lockless_run_alive(ns: &RunNamespace) -> bool {
    let young = |p: &Path| {
        std::fs::metadata(p)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_none_or(|age| age < Duration::from_secs(60))
    };
    if ns.leftover_files().iter().any(|p| young(p)) {
        return true;
    }
    let Ok(config) = ns.config() else {
        return true;
    };
    let mut alive = false;
    let listed = Node::<Ipc>::list(&config, |state| {
        if let NodeState::Alive(_) = state {
            alive = true;
        }
        CallbackProgression::Continue
    });
    // A listing that fails cannot prove the run dead.
    alive || listed.is_err()
}

/// Finishes the run directory of a run whose launcher died: `manifest.json` says it ended
/// incomplete and why, `events.jsonl` says so, and the summary and plot are drawn from what
/// was written.
fn finish_abandoned(run_dir: &Path, run_id: u64) -> bool {
    let mpath = run_dir.join(protocol::rundir::MANIFEST);
    let Ok(text) = std::fs::read_to_string(&mpath) else {
        return false;
    };
    let Ok(mut m) = serde_json::from_str::<serde_json::Value>(&text) else {
        return false;
    };
    if m["finished"] != json!(false) || m["run_id"] != json!(protocol::RunId(run_id).to_string()) {
        return false;
    }
    let why = "the launcher died during the run (found dead by a later flyloop)";
    m["complete"] = json!(false);
    m["finished"] = json!(true);
    m["ended"] = json!(why);
    if std::fs::write(&mpath, serde_json::to_string_pretty(&m).unwrap_or_default()).is_err() {
        return false;
    }
    let events = run_dir.join(protocol::rundir::EVENTS);
    if let Err(e) = append_abandoned(&events, why) {
        eprintln!("flyloop clean: {}: {e:#}", events.display());
    }
    let _ = crate::finish::postprocess(run_dir, false);
    true
}

/// Appends the `run_abandoned` event to a dead run's `events.jsonl`. A launcher killed in the
/// middle of a write leaves a cut-off last line; appending after it would leave that line in
/// the middle of the file, where the one reader (`protocol::rundir::read_events`) refuses it.
/// So the cut-off text is taken off the end and carried, whole, in the new event's
/// `cut_off_line`: nothing written is lost, and the file is whole lines again.
fn append_abandoned(events: &Path, why: &str) -> anyhow::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(events)
        .with_context(|| format!("cannot open {}", events.display()))?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes)?;
    let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let mut event = json!({"event": "run_abandoned", "reason": why});
    if whole < bytes.len() {
        event["cut_off_line"] = json!(String::from_utf8_lossy(&bytes[whole..]));
        f.set_len(whole as u64)?;
    }
    f.seek(std::io::SeekFrom::Start(whole as u64))?;
    f.write_all(format!("{event}\n").as_bytes())?;
    f.sync_data()?;
    Ok(())
}

/// Removes the shared memory of every dead flyloop run on this machine (of this user) and
/// finishes their run directories as incomplete; live runs are left alone.
pub fn clean_dead_runs() -> CleanReport {
    let mut report = CleanReport::default();
    for id in runs_with_files() {
        let ns = RunNamespace::new(id);
        let lock_path = namespace_lock_path(id);
        let mut run_dir = None;
        let mut held = None;
        if lock_path.exists() {
            match take_for_cleaning(&lock_path) {
                // Its launcher is gone: the lock names the run directory it was writing.
                Ok(Found::Taken(l)) => {
                    let text = std::fs::read_to_string(&lock_path).unwrap_or_default();
                    if text.trim().is_empty() && !older_than(&lock_path, UNNAMED_LOCK_GRACE) {
                        // A launcher that has created its lock file and not yet taken it:
                        // alive. Dropping `l` releases it (and does not remove the file).
                        drop(l);
                        report.alive += 1;
                        continue;
                    }
                    run_dir = serde_json::from_str::<serde_json::Value>(&text)
                        .ok()
                        .and_then(|v| v["run_dir"].as_str().map(PathBuf::from));
                    held = Some(l);
                }
                Ok(Found::Launcher) => {
                    report.alive += 1;
                    continue;
                }
                Ok(Found::Gone) => {
                    // Another cleaner removed the run while this one waited, or the run ended.
                    if ns.leftover_files().is_empty() {
                        report
                            .cleaned_by_another
                            .push(protocol::RunId(id).to_string());
                        continue;
                    }
                    // Files without a lock: judged as a lockless run's.
                    if lockless_run_alive(&ns) {
                        report.alive += 1;
                        continue;
                    }
                }
                Ok(Found::Held { launcher_pid }) => {
                    report.left.push(format!(
                        "run {id}: its lock {} is still held, {} s on, by a process other than its launcher (process {launcher_pid}, gone): another flyloop cleaning it; run `flyloop clean` again when it is done",
                        lock_path.display(),
                        CLEANER_WAIT.as_secs(),
                        id = protocol::RunId(id)
                    ));
                    continue;
                }
                Err(_) => continue,
            }
        } else if lockless_run_alive(&ns) {
            report.alive += 1;
            continue;
        }
        if mapped_by_a_process(&ns) {
            report.alive += 1;
            continue;
        }
        report.files += ns.remove_files();
        report.runs.push(protocol::RunId(id).to_string());
        if let Some(d) = run_dir {
            if finish_abandoned(&d, id) {
                report.finished_dirs.push(d);
            }
        }
        if let Some(mut l) = held {
            l.remove = true;
            report.files += 1;
        }
    }
    report
}

/// `flyloop clean`: prints what it removed.
pub fn run_clean() -> anyhow::Result<()> {
    let r = clean_dead_runs();
    for d in &r.finished_dirs {
        eprintln!(
            "flyloop clean: {} finished as incomplete (its launcher had died)",
            d.display()
        );
    }
    for id in &r.cleaned_by_another {
        eprintln!("flyloop clean: dead run {id} was removed by another flyloop while this one waited for it");
    }
    for why in &r.left {
        eprintln!("flyloop clean: left {why}");
    }
    eprintln!(
        "flyloop clean: removed the shared memory of {} dead run(s) ({} files and folders); {} run(s) alive left alone",
        r.runs.len(),
        r.files,
        r.alive
    );
    if !r.left.is_empty() {
        bail!("{} dead run(s) left (see above)", r.left.len());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch_dir(id: u64) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("flyloop-lock-test-{id}", id = protocol::RunId(id)));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A launcher that has created its namespace lock file and not yet locked it (the file is
    /// still empty) is alive: another run's cleaner leaves the file alone. It used to take the
    /// empty file for a dead run's and remove it, and the launcher's own lock then failed with
    /// "run id ... is in use ()" (seen with nine flights started at once).
    #[test]
    fn a_lock_file_not_yet_taken_is_left_to_its_launcher() {
        let id = crate::procs::new_run_id();
        std::fs::create_dir_all(iox_dir()).unwrap();
        let path = namespace_lock_path(id);
        std::fs::write(&path, "").unwrap();
        clean_dead_runs();
        assert!(path.exists(), "the cleaner removed a fresh lock file");
        let d = scratch_dir(id);
        drop(lock_namespace(id, &d).unwrap());
        assert!(!path.exists(), "the run removes its lock file when it ends");
        let _ = std::fs::remove_dir_all(&d);
    }

    /// A dead run's events.jsonl that ends in a cut-off line (its launcher was killed while
    /// writing) is still whole lines after the cleaner's `run_abandoned`, and the cut-off text
    /// is kept in that event. The cleaner used to append after the cut line, leaving it in the
    /// middle of the file, where the run-directory reader refuses the whole file.
    #[test]
    fn a_cut_off_event_line_is_carried_into_the_abandoned_event() {
        let abandon = |events_text: &str| {
            let id = crate::procs::new_run_id();
            let d = scratch_dir(id);
            let manifest = json!({"finished": false, "run_id": protocol::RunId(id).to_string()});
            std::fs::write(d.join(protocol::rundir::MANIFEST), manifest.to_string()).unwrap();
            let events = d.join(protocol::rundir::EVENTS);
            std::fs::write(&events, events_text).unwrap();
            assert!(finish_abandoned(&d, id));
            let read = protocol::rundir::read_events(&events);
            let _ = std::fs::remove_dir_all(&d);
            read.unwrap()
        };
        let cut = r#"{"event":"swap_sta"#;
        let read = abandon(&format!(
            "{}
{cut}",
            r#"{"event":"run_started"}"#
        ));
        let names: Vec<&str> = read
            .iter()
            .map(|e| e.value["event"].as_str().unwrap())
            .collect();
        assert_eq!(names, ["run_started", "run_abandoned"]);
        assert_eq!(read[1].value["cut_off_line"], cut);
        // A file of whole lines gets the event and no cut_off_line.
        let read = abandon(&format!(
            "{}
",
            r#"{"event":"run_started"}"#
        ));
        assert_eq!(read.len(), 2);
        assert!(read[1].value.get("cut_off_line").is_none());
    }

    /// A cleaner that holds a run's fresh lock for a moment (it names no run) is waited for.
    #[test]
    fn a_lock_held_for_a_moment_by_a_cleaner_is_waited_for() {
        let id = crate::procs::new_run_id();
        std::fs::create_dir_all(iox_dir()).unwrap();
        let path = namespace_lock_path(id);
        let cleaner = FileLock::try_take(&path, None).unwrap().unwrap();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            drop(cleaner);
        });
        let d = scratch_dir(id);
        let l = lock_namespace(id, &d);
        t.join().unwrap();
        assert!(l.is_ok(), "{:?}", l.err());
        drop(l);
        let _ = std::fs::remove_file(&path);
        let _ = std::fs::remove_dir_all(&d);
    }

    /// A dead run whose namespace lock another cleaner holds while it removes the run's files
    /// is not taken for alive: `clean_dead_runs` waits for that cleaner and returns with the
    /// files gone. It used to count the run as alive and return at once with the files still
    /// there (`flyloop clean` beside another run's cleaner; seen failing in CI).
    #[test]
    fn a_dead_run_that_another_cleaner_holds_is_gone_when_clean_returns() {
        let id = crate::procs::new_run_id();
        std::fs::create_dir_all(iox_dir()).unwrap();
        let d = scratch_dir(id);
        // The dead launcher: a process that has ended.
        let mut launcher = std::process::Command::new("true").spawn().unwrap();
        let pid = launcher.id();
        launcher.wait().unwrap();
        let started = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .unwrap()
            .as_secs();
        let holder = json!({"pid": pid, "run_dir": d, "run_id": protocol::RunId(id).to_string(), "started_unix_s": started});
        let path = namespace_lock_path(id);
        std::fs::write(&path, holder.to_string()).unwrap();
        let shm = PathBuf::from(format!("/dev/shm/{}test", RunNamespace::new(id).prefix()));
        std::fs::write(&shm, "x").unwrap();
        // The other cleaner: holds the lock, takes its time, removes the files and the lock.
        let mut other = FileLock::try_take(&path, None).unwrap().unwrap();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            RunNamespace::new(id).remove_files();
            other.remove = true;
            drop(other);
        });
        let r = clean_dead_runs();
        let (lock_left, shm_left) = (path.exists(), shm.exists());
        t.join().unwrap();
        let _ = std::fs::remove_file(&shm);
        let _ = std::fs::remove_file(&path);
        let _ = std::fs::remove_dir_all(&d);
        assert!(
            !lock_left && !shm_left,
            "clean_dead_runs returned with the dead run's files there (lock {lock_left}, shared memory {shm_left}): {r:?}"
        );
        let name = protocol::RunId(id).to_string();
        assert!(
            r.cleaned_by_another.contains(&name) || r.runs.contains(&name),
            "{r:?}"
        );
    }

    /// The holder text of a namespace lock names a live launcher only when its process runs
    /// and started before the text was written.
    #[test]
    fn a_holder_is_a_live_launcher_only_when_its_process_runs_and_is_old_enough() {
        let now = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .unwrap()
            .as_secs();
        let me = std::process::id();
        let text = |pid: u32, t: u64| json!({"pid": pid, "started_unix_s": t}).to_string();
        assert_eq!(launcher_alive(&text(me, now)), Ok(()));
        // The same process id, given to this process long after the text was written.
        assert_eq!(launcher_alive(&text(me, 1_000_000)), Err(u64::from(me)));
        let mut ended = std::process::Command::new("true").spawn().unwrap();
        let pid = ended.id();
        ended.wait().unwrap();
        assert_eq!(launcher_alive(&text(pid, now)), Err(u64::from(pid)));
        // A launcher that has taken its lock and not yet written its name.
        assert_eq!(launcher_alive(""), Ok(()));
    }
}
