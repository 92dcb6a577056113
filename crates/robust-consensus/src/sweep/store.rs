//! The output folder of a sweep: `sweep.json`, `results.csv`, and how a
//! run resumes, how shards are merged, and what is refused.
//!
//! # Files
//!
//! * `sweep.json`, written once when the folder is created:
//!   `format` (`"rcons-sweep 1"`), `definition` (see
//!   [`super::Sweep::definition`]: the restated base scenario, the axes and
//!   their values, the options, the columns), `points` (of the whole grid),
//!   `order` (how points are numbered), `shard` (`index`, `count`) and
//!   `shard_points`.
//! * `results.csv`: the header `point,<axis names>,<metrics>` and one row
//!   per finished point. Rows are appended as the points finish, each in one
//!   `write` of a whole line; when the run ends (all points done, or
//!   stopped by Ctrl-C) the file is rewritten in point order into a
//!   temporary file that is renamed over it, so a finished sweep's file is
//!   byte-identical however often it was interrupted and resumed.
//! * `.sweep.lock`: an advisory lock held while a process writes the
//!   folder (released by the kernel when the process dies, even by
//!   SIGKILL); a second process on the same folder is refused.
//!
//! # Resuming and refusing
//!
//! Rerunning the same sweep on the same folder reads `results.csv`, keeps
//! every complete row and computes only the missing points. A process
//! killed in the middle of a write can leave at most the last line
//! incomplete (no newline): it is dropped and the file truncated to the last
//! complete row. Anything else is refused, never mixed in: a folder with
//! files but no `sweep.json` (foreign), a `sweep.json` of another
//! definition or shard, a `results.csv` with another header, a row whose
//! point is out of range or outside the shard, repeated, with the wrong
//! number of fields, or whose axis values are not those of its point.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde_json::json;

use super::Sweep;

/// The results table.
pub const RESULTS_FILE: &str = "results.csv";
/// The sweep's description.
pub const SWEEP_FILE: &str = "sweep.json";
/// The lock.
pub const LOCK_FILE: &str = ".sweep.lock";
const FORMAT: &str = "rcons-sweep 1";
const ORDER: &str = "row-major: the last axis varies fastest, point = Σ_k i_k·Π_{l>k} n_l";

/// A slice `i/n` of the points: those with `point mod n = i`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// `i`, `0 ≤ i < n`.
    pub index: usize,
    /// `n ≥ 1`.
    pub count: usize,
}

impl Shard {
    /// All points.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parses `i/n`.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let bad = || format!("`{s}` is not a shard: write i/n with integers 0 ≤ i < n, e.g. 0/16");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (i, n): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if n == 0 || i >= n {
            return Err(format!(
                "`{s}`: the shard index must satisfy 0 ≤ i < n (here i = {i}, n = {n})"
            ));
        }
        Ok(Shard { index: i, count: n })
    }

    /// The shard of a Slurm array task: `SLURM_ARRAY_TASK_ID` (less
    /// `SLURM_ARRAY_TASK_MIN` when set) of `SLURM_ARRAY_TASK_COUNT`; None
    /// outside a job array.
    pub fn from_slurm(var: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>, String> {
        let (Some(id), Some(count)) = (var("SLURM_ARRAY_TASK_ID"), var("SLURM_ARRAY_TASK_COUNT")) else {
            return Ok(None);
        };
        let num = |name: &str, v: &str| -> Result<usize, String> {
            v.trim()
                .parse()
                .map_err(|_| format!("{name} = `{v}` is not a non-negative integer"))
        };
        let mut i = num("SLURM_ARRAY_TASK_ID", &id)?;
        let n = num("SLURM_ARRAY_TASK_COUNT", &count)?;
        if let Some(min) = var("SLURM_ARRAY_TASK_MIN") {
            i = i
                .checked_sub(num("SLURM_ARRAY_TASK_MIN", &min)?)
                .ok_or("SLURM_ARRAY_TASK_ID is below SLURM_ARRAY_TASK_MIN")?;
        }
        Shard::parse(&format!("{i}/{n}"))
            .map(Some)
            .map_err(|e| format!("from SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT: {e}; the array must be contiguous (e.g. --array=0-15)"))
    }

    /// Whether point `p` is in the shard.
    pub fn contains(&self, p: usize) -> bool {
        p % self.count == self.index
    }

    /// The number of points of the shard out of `total`.
    pub fn size(&self, total: usize) -> usize {
        total / self.count + usize::from(total % self.count > self.index)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Why a folder cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// An I/O error.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The folder holds files that are not a sweep's.
    #[error("{} holds files that are not an rcons sweep ({found}): choose an empty or new --out folder", dir.display())]
    Foreign {
        /// The folder.
        dir: PathBuf,
        /// Some of the files.
        found: String,
    },
    /// A folder to merge is not a sweep's.
    #[error("{} is not a sweep folder: it has no {SWEEP_FILE}", dir.display())]
    NotASweep {
        /// The folder.
        dir: PathBuf,
    },
    /// The folder belongs to a different sweep or shard.
    #[error("{} {what}: refusing to mix it in; use another --out folder (or remove this one to start over)", dir.display())]
    Different {
        /// The folder.
        dir: PathBuf,
        /// What differs.
        what: String,
    },
    /// A malformed file.
    #[error("{}{}: {problem}", path.display(), line.map(|l| format!(" line {l}")).unwrap_or_default())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// The line (1-based), where known.
        line: Option<usize>,
        /// What is wrong.
        problem: String,
    },
    /// Another process holds the folder.
    #[error("another rcons sweep is writing {} (its lock {LOCK_FILE} is held)", dir.display())]
    Busy {
        /// The folder.
        dir: PathBuf,
    },
    /// The shards do not cover the sweep.
    #[error("the folders miss {} of the {total} points: {}{}", points.len(), list(points), if points.len() > 10 { ", …" } else { "" })]
    Missing {
        /// The missing points.
        points: Vec<usize>,
        /// All points.
        total: usize,
    },
    /// Two folders disagree on a point.
    #[error("point {point} differs between {} and {}", a.display(), b.display())]
    Conflict {
        /// The point.
        point: usize,
        /// One folder.
        a: PathBuf,
        /// The other.
        b: PathBuf,
    },
}

fn list(points: &[usize]) -> String {
    points
        .iter()
        .take(10)
        .map(|p| p.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_owned(),
        source,
    }
}

/// What a row must look like: the header, the formatted values of each
/// axis, the number of points. Built from a [`Sweep`] or from the
/// definition in a `sweep.json` (so merging needs no scenario file).
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The header of `results.csv`.
    pub header: String,
    /// Per axis, its name and values (for the figures).
    pub axes: Vec<(String, Vec<f64>)>,
    /// Per axis, its values as written.
    pub axis_values: Vec<Vec<String>>,
    /// Points of the whole grid.
    pub points: usize,
}

impl Layout {
    /// The layout of a sweep.
    pub fn of(sweep: &Sweep) -> Self {
        Layout {
            header: sweep.header(),
            axes: sweep
                .axes
                .iter()
                .map(|a| (a.name.clone(), a.values.clone()))
                .collect(),
            axis_values: sweep
                .axes
                .iter()
                .map(|a| (0..a.values.len()).map(|i| a.format(i)).collect())
                .collect(),
            points: sweep.points(),
        }
    }

    fn from_definition(def: &serde_json::Value) -> Option<Self> {
        let header = def.get("columns")?.as_str()?.to_string();
        let mut axes = Vec::new();
        let mut axis_values = Vec::new();
        let mut points = 1usize;
        for a in def.get("axes")?.as_array()? {
            let name = a.get("name")?.as_str()?.to_string();
            let kind = match a.get("kind")?.as_str()? {
                "integer" => super::FieldKind::Integer,
                "text" => super::FieldKind::Text,
                _ => super::FieldKind::Float,
            };
            let values: Vec<f64> = a
                .get("values")?
                .as_array()?
                .iter()
                .map(|v| v.as_f64())
                .collect::<Option<_>>()?;
            points = points.checked_mul(values.len())?;
            let written: Vec<String> = if kind == super::FieldKind::Text {
                let labels: Vec<String> = a
                    .get("labels")?
                    .as_array()?
                    .iter()
                    .map(|v| v.as_str().map(str::to_string))
                    .collect::<Option<_>>()?;
                if labels.len() != values.len() {
                    return None;
                }
                labels
            } else {
                values.iter().map(|&v| kind.format(v)).collect()
            };
            axis_values.push(written);
            axes.push((name, values));
        }
        Some(Layout {
            header,
            axes,
            axis_values,
            points,
        })
    }

    fn columns(&self) -> usize {
        self.header.split(',').count()
    }

    fn axis_fields(&self, mut p: usize) -> Vec<&str> {
        let mut out = vec![""; self.axis_values.len()];
        for (k, vals) in self.axis_values.iter().enumerate().rev() {
            out[k] = &vals[p % vals.len()];
            p /= vals.len();
        }
        out
    }

    /// Checks one row; returns its point.
    fn check(&self, row: &str, shard: Shard) -> Result<usize, String> {
        let fields: Vec<&str> = row.split(',').collect();
        if fields.len() != self.columns() {
            return Err(format!(
                "{} fields, the header has {}",
                fields.len(),
                self.columns()
            ));
        }
        let p: usize = fields[0]
            .parse()
            .map_err(|_| format!("`{}` is not a point number", fields[0]))?;
        if p >= self.points {
            return Err(format!(
                "point {p} is out of range (the sweep has {} points)",
                self.points
            ));
        }
        if !shard.contains(p) {
            return Err(format!("point {p} is not in shard {shard}"));
        }
        let expected = self.axis_fields(p);
        if fields[1..=expected.len()] != expected[..] {
            return Err(format!(
                "the axis values {} are not those of point {p} ({})",
                fields[1..=expected.len()].join(","),
                expected.join(",")
            ));
        }
        // Every metric cell, by its column (module docs of `sweep`).
        let names: Vec<&str> = self.header.split(',').collect();
        for (k, (&name, &cell)) in names.iter().zip(&fields).enumerate().skip(1 + expected.len()) {
            let bad = |what: &str| format!("column {} ({name}) = `{cell}`: {what}", k + 1);
            match name {
                "holds" | "certified" | "mean_square_stable" => {
                    if !matches!(cell, "" | "true" | "false") {
                        return Err(bad("expected true, false or empty"));
                    }
                }
                "theorem" => {
                    if !matches!(cell, "" | "1" | "2" | "3") {
                        return Err(bad("expected 1, 2, 3 or empty"));
                    }
                }
                "mc_diverged" => {
                    if !cell.is_empty() && cell.parse::<u64>().is_err() {
                        return Err(bad("expected a count of runs"));
                    }
                }
                "status" => {
                    if !(cell == "ok"
                        || cell.starts_with("invalid scenario: ")
                        || cell.starts_with("no design: ")
                        || cell.starts_with("no simulation: "))
                    {
                        return Err(bad(
                            "expected ok, \"invalid scenario: …\", \"no design: …\" or \"no simulation: …\"",
                        ));
                    }
                }
                _ => {
                    if !cell.is_empty() && !cell.parse::<f64>().is_ok_and(f64::is_finite) {
                        return Err(bad("expected a finite number or empty"));
                    }
                }
            }
        }
        Ok(p)
    }

    /// Reads a `results.csv`: its complete rows by point, and whether an
    /// incomplete last line was found (its byte offset).
    fn read(&self, path: &Path, shard: Shard) -> Result<(BTreeMap<usize, String>, Option<u64>), StoreError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let corrupt = |line: usize, problem: String| StoreError::Corrupt {
            path: path.to_owned(),
            line: Some(line),
            problem,
        };
        let (complete, partial) = match text.rfind('\n') {
            Some(i) if i + 1 < text.len() => (&text[..=i], Some(i as u64 + 1)),
            Some(_) => (&text[..], None),
            None => ("", (!text.is_empty()).then_some(0)),
        };
        let mut lines = complete.lines();
        match lines.next() {
            Some(h) if h == self.header => {}
            Some(h) => {
                return Err(corrupt(
                    1,
                    format!("the header `{h}` is not this sweep's `{}`", self.header),
                ));
            }
            None => {
                return Err(StoreError::Corrupt {
                    path: path.to_owned(),
                    line: None,
                    problem: "the file has no header line".into(),
                });
            }
        }
        let mut rows = BTreeMap::new();
        for (i, row) in lines.enumerate() {
            let p = self.check(row, shard).map_err(|e| corrupt(i + 2, e))?;
            if rows.insert(p, row.to_string()).is_some() {
                return Err(corrupt(i + 2, format!("point {p} appears twice")));
            }
        }
        Ok((rows, partial))
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let tmp = path.with_extension("tmp");
    let mut f = File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

fn description(sweep_def: &serde_json::Value, points: usize, shard: Shard) -> String {
    let v = json!({
        "format": FORMAT,
        "definition": sweep_def,
        "points": points,
        "order": ORDER,
        "shard": { "index": shard.index, "count": shard.count },
        "shard_points": shard.size(points),
    });
    serde_json::to_string_pretty(&v).expect("JSON of plain values") + "\n"
}

/// Reads a `sweep.json`: the definition and the shard.
fn read_description(dir: &Path) -> Result<Option<(serde_json::Value, Shard)>, StoreError> {
    let path = dir.join(SWEEP_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let corrupt = |problem: &str| StoreError::Corrupt {
        path: path.clone(),
        line: None,
        problem: problem.to_string(),
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| corrupt(&format!("not JSON: {e}")))?;
    if v.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
        return Err(corrupt(&format!(
            "not a sweep description (format is not \"{FORMAT}\")"
        )));
    }
    let def = v
        .get("definition")
        .cloned()
        .ok_or_else(|| corrupt("no definition"))?;
    let shard = (|| {
        let s = v.get("shard")?;
        Some(Shard {
            index: s.get("index")?.as_u64()? as usize,
            count: s.get("count")?.as_u64()? as usize,
        })
    })()
    .filter(|s| s.count >= 1 && s.index < s.count)
    .ok_or_else(|| corrupt("no valid shard"))?;
    Ok(Some((def, shard)))
}

fn lock(dir: &Path) -> Result<File, StoreError> {
    let path = dir.join(LOCK_FILE);
    let f = OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(io(&path))?;
    match f.try_lock() {
        Ok(()) => Ok(f),
        Err(std::fs::TryLockError::WouldBlock) => Err(StoreError::Busy { dir: dir.to_owned() }),
        Err(std::fs::TryLockError::Error(e)) => Err(io(&path)(e)),
    }
}

/// Claims a folder for a definition and shard: checks or writes
/// `sweep.json`, refusing foreign and different folders.
fn claim(dir: &Path, def: &serde_json::Value, points: usize, shard: Shard) -> Result<File, StoreError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let guard = lock(dir)?;
    match read_description(dir)? {
        Some((d, s)) => {
            if &d != def {
                return Err(StoreError::Different {
                    dir: dir.to_owned(),
                    what: format!(
                        "holds a different sweep (its {SWEEP_FILE} has another scenario, axes or options)"
                    ),
                });
            }
            if s != shard {
                return Err(StoreError::Different {
                    dir: dir.to_owned(),
                    what: format!("holds shard {s} of this sweep, not {shard}"),
                });
            }
        }
        None => {
            let others: Vec<String> = std::fs::read_dir(dir)
                .map_err(io(dir))?
                .filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n != LOCK_FILE)
                .collect();
            if !others.is_empty() {
                return Err(StoreError::Foreign {
                    dir: dir.to_owned(),
                    found: others.iter().take(3).cloned().collect::<Vec<_>>().join(", "),
                });
            }
            write_atomic(&dir.join(SWEEP_FILE), description(def, points, shard).as_bytes())?;
        }
    }
    Ok(guard)
}

/// An open sweep folder: the finished rows, appending new ones.
#[derive(Debug)]
pub struct Store {
    dir: PathBuf,
    layout: Layout,
    shard: Shard,
    rows: BTreeMap<usize, String>,
    file: File,
    dropped_partial: bool,
    _lock: File,
}

impl Store {
    /// Opens (creating or resuming) the folder of a sweep's shard.
    pub fn open(dir: &Path, sweep: &Sweep, shard: Shard) -> Result<Store, StoreError> {
        let layout = Layout::of(sweep);
        let guard = claim(dir, &sweep.definition(), sweep.points(), shard)?;
        let path = dir.join(RESULTS_FILE);
        let (rows, partial) = if path.exists() {
            layout.read(&path, shard)?
        } else {
            write_atomic(&path, format!("{}\n", layout.header).as_bytes())?;
            (BTreeMap::new(), None)
        };
        let file = OpenOptions::new().append(true).open(&path).map_err(io(&path))?;
        if let Some(len) = partial {
            file.set_len(len).map_err(io(&path))?;
        }
        Ok(Store {
            dir: dir.to_owned(),
            layout,
            shard,
            rows,
            file,
            dropped_partial: partial.is_some(),
            _lock: guard,
        })
    }

    /// The finished rows, by point.
    pub fn rows(&self) -> &BTreeMap<usize, String> {
        &self.rows
    }

    /// Whether an incomplete last line (from a killed run) was dropped.
    pub fn dropped_partial(&self) -> bool {
        self.dropped_partial
    }

    /// The shard's points not finished yet, in order.
    pub fn todo(&self) -> Vec<usize> {
        (self.shard.index..self.layout.points)
            .step_by(self.shard.count)
            .filter(|p| !self.rows.contains_key(p))
            .collect()
    }

    /// The shard's size.
    pub fn shard_points(&self) -> usize {
        self.shard.size(self.layout.points)
    }

    /// Appends the row of a finished point (one write of the whole line).
    pub fn append(&mut self, point: usize, row: String) -> Result<(), StoreError> {
        let path = self.dir.join(RESULTS_FILE);
        self.file
            .write_all(format!("{row}\n").as_bytes())
            .map_err(io(&path))?;
        self.rows.insert(point, row);
        Ok(())
    }

    /// Rewrites `results.csv` in point order (atomically) and returns its
    /// rows.
    pub fn finish(self) -> Result<BTreeMap<usize, String>, StoreError> {
        write_atomic(
            &self.dir.join(RESULTS_FILE),
            table(&self.layout.header, &self.rows).as_bytes(),
        )?;
        Ok(self.rows)
    }
}

fn table(header: &str, rows: &BTreeMap<usize, String>) -> String {
    let mut out = String::with_capacity(header.len() + 1 + rows.values().map(|r| r.len() + 1).sum::<usize>());
    out.push_str(header);
    out.push('\n');
    for r in rows.values() {
        out.push_str(r);
        out.push('\n');
    }
    out
}

/// The result of a merge: the header and the rows of the whole sweep.
#[derive(Debug)]
pub struct Merged {
    /// The header.
    pub header: String,
    /// The axes' names and values.
    pub axes: Vec<(String, Vec<f64>)>,
    /// Every point's row.
    pub rows: BTreeMap<usize, String>,
    /// The definition.
    pub definition: serde_json::Value,
}

/// Merges shard folders into `out`: the `results.csv` (and `sweep.json`)
/// an unsharded run of the same sweep writes. Refuses folders of different
/// sweeps, rows that disagree and missing points.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<Merged, StoreError> {
    let mut reference: Option<(serde_json::Value, PathBuf, Layout)> = None;
    let mut rows: BTreeMap<usize, (String, usize)> = BTreeMap::new();
    for (k, dir) in dirs.iter().enumerate() {
        let (def, shard) =
            read_description(dir)?.ok_or_else(|| StoreError::NotASweep { dir: dir.clone() })?;
        let layout = match &reference {
            None => {
                let layout = Layout::from_definition(&def).ok_or_else(|| StoreError::Corrupt {
                    path: dir.join(SWEEP_FILE),
                    line: None,
                    problem: "the definition has no valid axes or columns".into(),
                })?;
                reference = Some((def, dir.clone(), layout.clone()));
                layout
            }
            Some((d, first, layout)) => {
                if *d != def {
                    return Err(StoreError::Different {
                        dir: dir.clone(),
                        what: format!("holds a different sweep than {}", first.display()),
                    });
                }
                layout.clone()
            }
        };
        let (found, _partial) = layout.read(&dir.join(RESULTS_FILE), shard)?;
        for (p, row) in found {
            match rows.get(&p) {
                Some((other, j)) if *other != row => {
                    return Err(StoreError::Conflict {
                        point: p,
                        a: dirs[*j].clone(),
                        b: dir.clone(),
                    });
                }
                Some(_) => {}
                None => {
                    rows.insert(p, (row, k));
                }
            }
        }
    }
    let Some((def, _, layout)) = reference else {
        return Err(StoreError::Missing {
            points: Vec::new(),
            total: 0,
        });
    };
    let missing: Vec<usize> = (0..layout.points).filter(|p| !rows.contains_key(p)).collect();
    if !missing.is_empty() {
        return Err(StoreError::Missing {
            points: missing,
            total: layout.points,
        });
    }
    let rows: BTreeMap<usize, String> = rows.into_iter().map(|(p, (r, _))| (p, r)).collect();
    let _guard = claim(out, &def, layout.points, Shard::WHOLE)?;
    write_atomic(&out.join(RESULTS_FILE), table(&layout.header, &rows).as_bytes())?;
    Ok(Merged {
        header: layout.header,
        axes: layout.axes,
        rows,
        definition: def,
    })
}
