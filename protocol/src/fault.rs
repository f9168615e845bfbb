//! Deliberate misbehaviour, for the fault tests: the environment variable `FLYLOOP_FAULT`
//! holds comma-separated entries `<process>-<instance>:<kind>[:<n>]`, for instance
//! `circuit-3:crash-at:60` (the first circuit kills itself with SIGKILL when it reaches interval
//! 60). Kinds: `crash-at:N`, `hang-at:N` (stops answering, ignores everything), `late-ms:M`
//! (every answer M ms late), `nan-at:N` and `huge-at:N` (a circuit's command of interval N is
//! NaN or far out of range), `ignore-sigterm`. A process with no entry behaves.

/// One injected fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    None,
    CrashAt(u64),
    HangAt(u64),
    LateMs(u64),
    NanAt(u64),
    HugeAt(u64),
    IgnoreSigterm,
}

/// Parses one `<kind>[:<n>]`.
pub fn parse_kind(s: &str) -> Result<Fault, String> {
    if s == "ignore-sigterm" {
        return Ok(Fault::IgnoreSigterm);
    }
    let (k, v) = s
        .split_once(':')
        .ok_or_else(|| format!("fault {s:?}: expected KIND:N"))?;
    let n: u64 = v.parse().map_err(|e| format!("fault {s:?}: {e}"))?;
    Ok(match k {
        "crash-at" => Fault::CrashAt(n),
        "hang-at" => Fault::HangAt(n),
        "late-ms" => Fault::LateMs(n),
        "nan-at" => Fault::NanAt(n),
        "huge-at" => Fault::HugeAt(n),
        _ => return Err(format!("fault {s:?}: unknown kind {k:?} (crash-at, hang-at, late-ms, nan-at, huge-at, ignore-sigterm)")),
    })
}

/// The fault `FLYLOOP_FAULT` gives process `name` instance `instance` (`None` when none).
pub fn from_env(name: &str, instance: u64) -> Result<Fault, String> {
    let Ok(spec) = std::env::var("FLYLOOP_FAULT") else {
        return Ok(Fault::None);
    };
    let me = format!("{name}-{instance}:");
    for entry in spec.split(',').map(str::trim) {
        if let Some(kind) = entry.strip_prefix(&me) {
            return parse_kind(kind);
        }
    }
    Ok(Fault::None)
}

/// The fault `FLYLOOP_TRIO_FAULT` gives a trio worker `name` instance `instance` for the point
/// whose run directory is named `point` (entries `<process>-<instance>@<point>:<kind>[:<n>]`,
/// comma-separated; for the trio tests: one point of a sweep misbehaves, the others not).
/// Unlike `FLYLOOP_FAULT` it does not make a sweep fly its points with fresh processes.
pub fn for_point(name: &str, instance: u64, point: &str) -> Result<Fault, String> {
    let Ok(spec) = std::env::var("FLYLOOP_TRIO_FAULT") else {
        return Ok(Fault::None);
    };
    let me = format!("{name}-{instance}@{point}:");
    for entry in spec.split(',').map(str::trim) {
        if let Some(kind) = entry.strip_prefix(&me) {
            return parse_kind(kind);
        }
    }
    Ok(Fault::None)
}

/// Acts out crash and hang faults due at `interval`, and lateness.
pub fn act(f: Fault, interval: u64) {
    match f {
        Fault::CrashAt(n) if interval >= n => {
            // SAFETY: sends SIGKILL to this very process.
            unsafe {
                libc_kill_self();
            }
        }
        Fault::HangAt(n) if interval >= n => loop {
            std::thread::sleep(std::time::Duration::from_secs(1));
        },
        Fault::LateMs(ms) => std::thread::sleep(std::time::Duration::from_millis(ms)),
        _ => {}
    }
}

extern "C" {
    fn kill(pid: i32, sig: i32) -> i32;
    fn getpid() -> i32;
}

unsafe fn libc_kill_self() {
    const SIGKILL: i32 = 9;
    kill(getpid(), SIGKILL);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse() {
        assert_eq!(parse_kind("crash-at:60"), Ok(Fault::CrashAt(60)));
        assert_eq!(parse_kind("ignore-sigterm"), Ok(Fault::IgnoreSigterm));
        assert!(parse_kind("explode:1").is_err());
        assert!(parse_kind("crash-at").is_err());
    }
}
