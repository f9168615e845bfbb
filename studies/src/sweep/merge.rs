//! `flyloop sweep merge`: the shards' result files joined into the table an unsharded sweep
//! writes (`results.csv`, `timing.csv`, `results.columns.json`, `results.parquet`), then the
//! figures.

use super::results::{
    legacy_results_header, results_columns, results_header, write_atomic, SweepRecord,
    TIMING_HEADER,
};
use super::Shard;
use anyhow::{anyhow, bail, Context};
use std::io::Write;
use std::path::{Path, PathBuf};

/// One shard's files: the shard, its `results.shard-I-of-N.csv` and its timing file.
type ShardFiles = (Shard, PathBuf, PathBuf);

/// Joins the shard result files found in `dirs` into `out/results.csv` (and `timing.csv`):
/// exactly the table an unsharded sweep writes. Refuses shards of different sweeps, a missing
/// or doubled shard, and a point missing or present twice.
pub fn merge(dirs: &[PathBuf], out: &Path) -> anyhow::Result<PathBuf> {
    if dirs.is_empty() {
        bail!("sweep merge: give the output folders of the shards");
    }
    let rec = SweepRecord::read(&dirs[0])?;
    let shard_files = find_shards(dirs, &rec)?;
    check_every_shard(dirs, &shard_files)?;
    let (text, timing) = gather_rows(&rec, &shard_files)?;
    write_merged(dirs, out, &rec, &text, &timing)
}

/// The shard files in `dirs`, each shard once, after checking that every folder holds the
/// sweep of `rec` (a shard found twice must be the same bytes).
fn find_shards(dirs: &[PathBuf], rec: &SweepRecord) -> anyhow::Result<Vec<ShardFiles>> {
    let mut shard_files: Vec<ShardFiles> = Vec::new();
    for d in dirs {
        let r = SweepRecord::read(d)?;
        if r.points != rec.points || r.axes != rec.axes {
            bail!(
                "sweep merge: {} holds another sweep than {} ({} points against {})",
                d.display(),
                dirs[0].display(),
                r.points.len(),
                rec.points.len()
            );
        }
        let entries =
            std::fs::read_dir(d).with_context(|| format!("cannot list {}", d.display()))?;
        let mut names: Vec<String> = entries
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        for n in names {
            let Some(tag) = n
                .strip_prefix("results.shard-")
                .and_then(|t| t.strip_suffix(".csv"))
            else {
                continue;
            };
            let (i, c) = tag
                .split_once("-of-")
                .ok_or_else(|| anyhow!("{}: unexpected file {n}", d.display()))?;
            let s = Shard::parse(&format!("{i}/{c}"))
                .with_context(|| format!("{}: file {n}", d.display()))?;
            if shard_files.iter().any(|(x, ..)| *x == s) {
                // The same shard in two folders: keep the first, as long as it is identical.
                let (_, first, _) = shard_files
                    .iter()
                    .find(|(x, ..)| *x == s)
                    .unwrap_or_else(|| unreachable!());
                if std::fs::read(first)? != std::fs::read(d.join(&n))? {
                    bail!(
                        "sweep merge: shard {} appears twice with different results ({} and {})",
                        s.tag(),
                        first.display(),
                        d.join(&n).display()
                    );
                }
                continue;
            }
            shard_files.push((s, d.join(&n), d.join(format!("timing.shard-{tag}.csv"))));
        }
    }
    Ok(shard_files)
}

/// Refuses no shards, shards of different counts, and missing shards.
fn check_every_shard(dirs: &[PathBuf], shard_files: &[ShardFiles]) -> anyhow::Result<()> {
    if shard_files.is_empty() {
        bail!(
            "sweep merge: no results.shard-*.csv in {}",
            dirs.iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let count = shard_files[0].0.count;
    if let Some((s, p, _)) = shard_files.iter().find(|(s, ..)| s.count != count) {
        bail!(
            "sweep merge: {} is shard {} but other shards are out of {count}",
            p.display(),
            s.tag()
        );
    }
    let missing: Vec<usize> = (0..count)
        .filter(|i| !shard_files.iter().any(|(s, ..)| s.index == *i))
        .collect();
    if !missing.is_empty() {
        bail!(
            "sweep merge: shards {} of {count} are missing (run them, or give the folders that hold them)",
            missing
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}

/// The merged `results.csv` and `timing.csv` texts, rows in point order; refuses a row of
/// another shard, a point twice and a point missing.
fn gather_rows(rec: &SweepRecord, shard_files: &[ShardFiles]) -> anyhow::Result<(String, String)> {
    let header = results_header(&rec.axes);
    let legacy = legacy_results_header(&rec.axes);
    let mut rows: Vec<Option<String>> = vec![None; rec.points.len()];
    let mut trows: Vec<Option<String>> = vec![None; rec.points.len()];
    for (s, rp, tp) in shard_files {
        let text = std::fs::read_to_string(rp)?;
        let mut lines = text.lines();
        let h = lines.next();
        if h != Some(header.as_str()) && h != Some(legacy.as_str()) {
            let have: Vec<&str> = h.unwrap_or_default().split(',').collect();
            let lacking: Vec<&str> = super::metrics::METRICS
                .iter()
                .map(|m| m.name)
                .filter(|m| !have.contains(m))
                .collect();
            if !lacking.is_empty() {
                bail!(
                    "sweep merge: {} has no column {} (written by an older flyloop): run that \
                     shard again with this one",
                    rp.display(),
                    lacking.join(", ")
                );
            }
            bail!("sweep merge: {} has another header", rp.display());
        }
        for line in lines {
            let idx: usize = line
                .split(',')
                .next()
                .and_then(|x| x.parse().ok())
                .ok_or_else(|| anyhow!("{}: a row without a point number", rp.display()))?;
            if idx >= rows.len() || !s.contains(idx) {
                bail!(
                    "sweep merge: {} lists point {idx}, which is not in shard {}",
                    rp.display(),
                    s.tag()
                );
            }
            if rows[idx].replace(line.to_string()).is_some() {
                bail!("sweep merge: point {idx} appears twice");
            }
        }
        if let Ok(t) = std::fs::read_to_string(tp) {
            for line in t.lines().skip(1) {
                if let Some(idx) = line.split(',').next().and_then(|x| x.parse::<usize>().ok()) {
                    if idx < trows.len() {
                        trows[idx] = Some(line.to_string());
                    }
                }
            }
        }
    }
    let missing: Vec<&str> = rows
        .iter()
        .zip(&rec.points)
        .filter(|(r, _)| r.is_none())
        .map(|(_, p)| p.label.as_str())
        .collect();
    if !missing.is_empty() {
        bail!(
            "sweep merge: {} points have no row (first: {}): their shard did not finish",
            missing.len(),
            missing[0]
        );
    }
    let mut text = format!("{header}\n");
    for r in rows.into_iter().flatten() {
        text.push_str(&r);
        text.push('\n');
    }
    let mut t = format!("{TIMING_HEADER}\n");
    for r in trows.into_iter().flatten() {
        t.push_str(&r);
        t.push('\n');
    }
    Ok((text, t))
}

/// Writes the merged table into `out` (with `sweep.json` when `out` is a new folder), then
/// draws the figures from the points found in `out` and `dirs`.
fn write_merged(
    dirs: &[PathBuf],
    out: &Path,
    rec: &SweepRecord,
    text: &str,
    timing: &str,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out)?;
    if out != dirs[0].as_path() {
        if !out.join("sweep.json").exists() {
            write_atomic(&out.join("sweep.json"), &serde_json::to_string_pretty(rec)?)?;
        } else if SweepRecord::read(out)?.points != rec.points {
            bail!("sweep merge: {} holds another sweep", out.display());
        }
    }
    let results = out.join("results.csv");
    write_atomic(&results, text)?;
    write_atomic(
        &out.join("results.columns.json"),
        &results_columns(&rec.axes),
    )?;
    super::parquet_out::write_beside(&results)?;
    write_atomic(&out.join("timing.csv"), timing)?;
    let mut search = vec![out.to_path_buf()];
    search.extend(dirs.iter().cloned());
    if let Err(e) = super::plots::draw_all(out, &search) {
        eprintln!("sweep merge: the figures could not be drawn: {e:#}");
    }
    let _ = std::io::stderr().flush();
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::Sweep;

    fn sweep(values: &str) -> Sweep {
        let text = format!(
            "[sweep]\nname = \"m\"\n[[axis]]\npath = \"schedule.delay_wingbeats\"\nname = \"Td\"\nvalues = {values}\n"
        );
        Sweep::from_text(&text, "m", Path::new(".")).unwrap()
    }

    /// A shard folder: the sweep's record and the given shard files (name, text).
    fn shard_dir(name: &str, s: &Sweep, files: &[(&str, String)]) -> PathBuf {
        let d = std::env::temp_dir().join(format!("studies-merge-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let rec = serde_json::to_string_pretty(&SweepRecord::of(s)).unwrap();
        std::fs::write(d.join("sweep.json"), rec).unwrap();
        for (n, t) in files {
            std::fs::write(d.join(n), t).unwrap();
        }
        d
    }

    fn row(s: &Sweep, i: usize) -> String {
        crate::sweep::results::results_row(&s.points[i], Err(&"x".to_string()))
    }

    fn refusal(dirs: &[PathBuf]) -> String {
        let out = dirs[0].join("out");
        let e = format!("{:#}", merge(dirs, &out).unwrap_err());
        assert!(
            !out.join("results.csv").exists(),
            "a refused merge wrote results"
        );
        e
    }

    #[test]
    fn shards_of_another_sweep_are_refused() {
        let a = sweep("[0.0, 1.0]");
        let b = sweep("[0.0, 2.0]");
        let h = results_header(&a.axes);
        let da = shard_dir(
            "other-a",
            &a,
            &[("results.shard-0-of-2.csv", format!("{h}\n{}\n", row(&a, 0)))],
        );
        let db = shard_dir(
            "other-b",
            &b,
            &[("results.shard-1-of-2.csv", format!("{h}\n{}\n", row(&b, 1)))],
        );
        let e = refusal(&[da.clone(), db.clone()]);
        assert!(e.contains("holds another sweep"), "{e}");
        for d in [da, db] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }

    #[test]
    fn a_missing_shard_a_doubled_point_and_a_stray_row_are_refused() {
        let s = sweep("[0.0, 1.0, 2.0]");
        let h = results_header(&s.axes);
        let d = shard_dir(
            "missing",
            &s,
            &[(
                "results.shard-0-of-2.csv",
                format!("{h}\n{}\n{}\n", row(&s, 0), row(&s, 2)),
            )],
        );
        let e = refusal(std::slice::from_ref(&d));
        assert!(e.contains("shards 1 of 2 are missing"), "{e}");

        let twice = format!("{h}\n{}\n{}\n", row(&s, 0), row(&s, 0));
        let d2 = shard_dir("twice", &s, &[("results.shard-0-of-1.csv", twice)]);
        let e = refusal(std::slice::from_ref(&d2));
        assert!(e.contains("point 0 appears twice"), "{e}");

        let stray = format!("{h}\n{}\n", row(&s, 1));
        let d3 = shard_dir(
            "stray",
            &s,
            &[
                ("results.shard-0-of-2.csv", stray),
                ("results.shard-1-of-2.csv", format!("{h}\n")),
            ],
        );
        let e = refusal(std::slice::from_ref(&d3));
        assert!(
            e.contains("lists point 1, which is not in shard shard-0-of-2"),
            "{e}"
        );
        for d in [d, d2, d3] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}
