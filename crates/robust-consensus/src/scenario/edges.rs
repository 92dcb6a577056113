//! The edge-list reader of `graph.edges_file`: one `i,j` pair per line
//! (1-based agents), `#` comments and a header line allowed.

use super::*;

/// Reads an edge-list CSV (header `from,to`, one edge per line, agents
/// numbered from 1). Errors name the line.
pub fn read_edges_csv(path: &Path) -> Result<Vec<(i64, i64)>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let text = String::from_utf8(bytes).map_err(|_| format!("{} is not UTF-8 text", path.display()))?;
    let at = |i: usize, problem: String| format!("{} line {}: {problem}", path.display(), i + 1);
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    match lines.next() {
        Some((_, h)) if h.trim().replace(' ', "") == "from,to" => {}
        Some((i, h)) => return Err(at(i, format!("the header must be `from,to`, found `{h}`"))),
        None => {
            return Err(format!(
                "{} is empty; expected a header `from,to` and one edge per line",
                path.display()
            ));
        }
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let parse = |s: &str| s.parse::<i64>().ok();
        match cells.as_slice() {
            [a, b] => match (parse(a), parse(b)) {
                (Some(a), Some(b)) => out.push((a, b)),
                _ => return Err(at(i, format!("`{line}` is not two agent numbers"))),
            },
            _ => return Err(at(i, format!("expected `from,to`, found `{line}`"))),
        }
    }
    Ok(out)
}
