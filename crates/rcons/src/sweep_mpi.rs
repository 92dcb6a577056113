//! `rcons sweep` across MPI ranks (cargo feature `mpi`): started by
//! `mpirun -n R rcons sweep FILE --out DIR`, it writes the same `DIR` (and
//! the same `results.csv`, byte for byte) as one process would.
//!
//! Rank 0 owns the folder: it opens or resumes it (every check of
//! [`robust_consensus::sweep::store`] applies) and broadcasts the points
//! still to do. The ranks then work in rounds: in each round every rank
//! evaluates its next batch of points (one per worker thread, in parallel),
//! the rows are gathered on rank 0, which appends them to `results.csv`,
//! and an all-reduce decides whether to stop (Ctrl-C on any rank, or a
//! write failure on rank 0). A killed job loses at most the round in
//! flight; rerunning it (with any number of ranks, or without MPI) resumes
//! from the rows rank 0 wrote.

use std::sync::atomic::Ordering;
use std::time::Instant;

use mpi::Count;
use mpi::datatype::PartitionMut;
use mpi::traits::*;
use rayon::prelude::*;
use robust_consensus::sweep::store::{Shard, Store};

use crate::Failure;
use crate::sweep_common::{
    Args, Progress, STOP, check_sweep_out, conclude, folder_failure, install_interrupt, load, pool,
    store_failure,
};

/// Whether the process was started by an MPI launcher.
pub fn launched() -> bool {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS"]
        .iter()
        .any(|k| std::env::var_os(k).is_some())
}

fn silent(status: u8) -> Failure {
    Failure {
        status,
        message: String::new(),
    }
}

pub fn run(args: Args) -> Result<(), Failure> {
    let universe = mpi::initialize().ok_or_else(|| Failure {
        status: 1,
        message: "MPI could not be initialised".into(),
    })?;
    let world = universe.world();
    let (rank, size) = (world.rank(), world.size());
    let root = world.process_at_rank(0);
    let is_root = rank == 0;
    let started = Instant::now();

    // Every rank reads the definition; only rank 0 reports problems.
    let prepared = load(&args.file).and_then(|s| {
        if args.shard.is_some() {
            Err(crate::bad_input(
                "--shard does not combine with MPI ranks: the ranks share the whole sweep",
            ))
        } else {
            Ok(s)
        }
    });
    let pool = pool(args.threads);
    let mut store = None;
    let mut status: u8 = match (&prepared, &pool) {
        (Err(f), _) | (_, Err(f)) => f.status,
        _ => 0,
    };
    if is_root && status == 0 {
        if let Err(f) = check_sweep_out(&args.out) {
            return finish_error(&root, f);
        }
        match Store::open(&args.out, prepared.as_ref().expect("checked"), Shard::WHOLE) {
            Ok(s) => store = Some(s),
            Err(e) => return finish_error(&root, folder_failure(e)),
        }
    }
    root.broadcast_into(&mut status);
    if status != 0 {
        return match (is_root, prepared, pool) {
            (true, Err(f), _) | (true, _, Err(f)) => Err(f),
            _ => Err(silent(status)),
        };
    }
    let sweep = prepared.expect("checked");
    let pool = pool.expect("checked");

    // The points to do, from rank 0.
    let mut todo: Vec<u64> = store
        .as_ref()
        .map(|s| s.todo().into_iter().map(|p| p as u64).collect())
        .unwrap_or_default();
    let mut len = todo.len() as u64;
    root.broadcast_into(&mut len);
    todo.resize(len as usize, 0);
    if len > 0 {
        root.broadcast_into(&mut todo[..]);
    }
    let total = sweep.points();
    let resumed = total - len as usize;
    if is_root && resumed > 0 && !args.quiet {
        eprintln!(
            "resuming: {resumed} of {total} points already in {}",
            args.out.display()
        );
    }
    install_interrupt();
    let batch = pool.current_num_threads().max(1);
    let round = batch * size as usize;
    let mut progress = is_root.then(|| Progress::new(total, resumed, args.quiet));
    let mut failure = None;
    for start in (0..todo.len()).step_by(round) {
        let mine_start = (start + rank as usize * batch).min(todo.len());
        let mine_end = (mine_start + batch).min(todo.len()).min(start + round);
        let mine = &todo[mine_start..mine_end];
        let rows: Vec<String> =
            pool.install(|| mine.par_iter().map(|&p| sweep.evaluate(p as usize)).collect());
        let mut bytes = Vec::new();
        for r in &rows {
            bytes.extend_from_slice(r.as_bytes());
            bytes.push(b'\n');
        }
        if bytes.is_empty() {
            // MPI refuses empty buffers on some paths: send a blank line.
            bytes.push(b'\n');
        }
        let count = bytes.len() as Count;
        if is_root {
            let mut counts = vec![0 as Count; size as usize];
            root.gather_into_root(&count, &mut counts[..]);
            let displs: Vec<Count> = counts
                .iter()
                .scan(0, |acc, &c| {
                    let d = *acc;
                    *acc += c;
                    Some(d)
                })
                .collect();
            let mut all = vec![0u8; counts.iter().sum::<Count>() as usize];
            {
                let mut part = PartitionMut::new(&mut all[..], counts, &displs[..]);
                root.gather_varcount_into_root(&bytes[..], &mut part);
            }
            let text = String::from_utf8_lossy(&all).into_owned();
            let s = store.as_mut().expect("rank 0 holds the store");
            let mut n = 0;
            for line in text.lines().filter(|l| !l.is_empty()) {
                let p: usize = line
                    .split(',')
                    .next()
                    .and_then(|f| f.parse().ok())
                    .unwrap_or(usize::MAX);
                if let Err(e) = s.append(p, line.to_string()) {
                    failure = Some(store_failure(e));
                    break;
                }
                n += 1;
            }
            if let Some(pr) = progress.as_mut() {
                pr.tick(n);
            }
        } else {
            root.gather_into(&count);
            root.gather_varcount_into(&bytes[..]);
        }
        let local: i32 = i32::from(STOP.load(Ordering::SeqCst) || failure.is_some());
        let mut any = 0i32;
        world.all_reduce_into(&local, &mut any, mpi::collective::SystemOperation::max());
        if any != 0 {
            break;
        }
    }
    if let Some(p) = progress {
        p.finish();
    }
    if !is_root {
        return Ok(());
    }
    if let Some(f) = failure {
        return Err(f);
    }
    let store = store.expect("rank 0 holds the store");
    let computed = store.rows().len() - resumed;
    conclude(
        &sweep,
        store,
        &args.out,
        Shard::WHOLE,
        (computed, started),
        args.quiet,
    )
}

/// Rank 0 could not open the folder: tell the others, then fail.
fn finish_error<P: Root>(root: &P, f: Failure) -> Result<(), Failure> {
    let mut status = f.status;
    root.broadcast_into(&mut status);
    Err(f)
}
