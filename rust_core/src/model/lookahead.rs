//! Lookahead search over a model: the robustness of each first action over
//! its best continuation of `H` steps.

use super::{Dynamics, MAX_ROLLOUT_SEQUENCES};
use crate::decode::check_finite_param;
use crate::decode::check_len;
use crate::error::{Error, Result};


/// Lookahead robustness for horizon `H >= 1`: into `out` (A,), for each
/// first action `a`, the best over continuations `a, c_2 .. c_H` (under the
/// model) of the *worst* robustness along the path,
/// `out[a] = max_c min_k score(prefix + path[..k])`. So `out[a] >= margin`
/// exactly when some length-`H` continuation stays satisfying at every step,
/// and HCD on `out` keeps only actions that do not walk into a dead end
/// within `H` steps. `H = 1` is the paper's one-step robustness.
///
/// `score(sequences, k, r)` scores `M` candidate sequences of `k` states,
/// `(M, k, n)` row-major, each appended to the executed prefix (the online
/// monitor's `peek_sequences`), into `r` (M,).
///
/// Bounded search with pruning: level by level, only paths whose robustness
/// is still `>= margin` are expanded, so at most `A + A^2 + .. + A^H`
/// sequences are scored (far fewer near unsafe regions); `A^H` must not
/// exceed [`MAX_ROLLOUT_SEQUENCES`]. For an action whose every path fails
/// before depth `H`, `out[a]` is the best path-minimum at the deepest level
/// reached (below the margin). Returns the number of sequences scored.
/// Allocates its frontier (not for the innermost loop).
pub fn lookahead_into<D: Dynamics + ?Sized>(
    model: &D,
    state: &[f64],
    horizon: usize,
    margin: f64,
    mut score: impl FnMut(&[f64], usize, &mut [f64]) -> Result<()>,
    out: &mut [f64],
) -> Result<usize> {
    let (na, n) = (model.n_actions(), model.state_dim());
    if horizon == 0 {
        return Err(Error::InvalidArgument("lookahead horizon must be at least 1 (1 = the paper's rule)".into()));
    }
    let too_many = u32::try_from(horizon).ok().and_then(|h| na.checked_pow(h)).is_none_or(|c| c > MAX_ROLLOUT_SEQUENCES);
    if too_many {
        return Err(Error::InvalidArgument(format!(
            "{na} actions ^ horizon {horizon} exceeds {MAX_ROLLOUT_SEQUENCES} sequences; use a smaller horizon"
        )));
    }
    check_finite_param("margin", margin, false)?;
    check_len("lookahead output", out.len(), na)?;
    let mut scored_checked = |seqs: &[f64], k: usize, r: &mut [f64]| -> Result<()> {
        score(seqs, k, r)?;
        match r.iter().position(|v| v.is_nan()) {
            Some(i) => Err(Error::NonFinite(format!("the lookahead score of sequence {i} (length {k}) is NaN"))),
            None => Ok(()),
        }
    };

    // frontier: sequences (M, k, n), their root action and path-minimum
    let mut seqs = vec![0.0; na * n];
    model.predict(state, &mut seqs)?;
    let mut roots: Vec<usize> = (0..na).collect();
    let mut path_min = vec![0.0; na];
    scored_checked(&seqs, 1, &mut path_min)?;
    out.copy_from_slice(&path_min);
    let mut scored = na;
    let mut successors = vec![0.0; na * n];
    for k in 2..=horizon {
        let survivors: Vec<usize> = (0..roots.len()).filter(|&i| path_min[i] >= margin).collect();
        if survivors.is_empty() {
            break;
        }
        let m = survivors.len() * na;
        let mut next = Vec::with_capacity(m * k * n);
        let mut next_roots = Vec::with_capacity(m);
        let mut next_min = Vec::with_capacity(m);
        for &i in &survivors {
            let seq = &seqs[i * (k - 1) * n..(i + 1) * (k - 1) * n];
            model.predict(&seq[(k - 2) * n..], &mut successors)?;
            for succ in successors.chunks_exact(n) {
                next.extend_from_slice(seq);
                next.extend_from_slice(succ);
                next_roots.push(roots[i]);
                next_min.push(path_min[i]);
            }
        }
        let mut r = vec![0.0; m];
        scored_checked(&next, k, &mut r)?;
        scored += m;
        // roots reached at this depth take their best path-minimum here
        for &root in next_roots.iter() {
            out[root] = f64::NEG_INFINITY;
        }
        for ((rj, &parent), &root) in r.iter_mut().zip(&next_min).zip(&next_roots) {
            *rj = rj.min(parent);
            out[root] = out[root].max(*rj);
        }
        seqs = next;
        roots = next_roots;
        path_min = r;
    }
    Ok(scored)
}

