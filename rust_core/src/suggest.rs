//! "Did you mean ...?" for mistyped names (variables, regions, keywords,
//! named specs, modes, CLI choices): the one place the suggestion rule lives,
//! so every error site suggests the same way.
//!
//! The rule: the known name at the smallest optimal-string-alignment
//! distance (Levenshtein plus transposition of two adjacent characters, so
//! `alwyas` is one edit from `always`), compared case-insensitively, if that
//! distance is at most a third of the longer name (at least 1); ties go to
//! the name listed first. Nothing is suggested for a name that is itself
//! known, or when nothing is close: a wrong guess misleads more than none.
//!
//! ```
//! use safedec_core::suggest::{did_you_mean, suggest};
//! assert_eq!(suggest("alwyas", ["always", "eventually"]), Some("always"));
//! assert_eq!(suggest("avoidd", ["avoid", "ordered", "no_return", "geofence"]), Some("avoid"));
//! assert_eq!(suggest("speed", ["x", "y", "theta"]), None);
//! assert_eq!(did_you_mean("thetaa", ["x", "y", "theta"]), "; did you mean `theta`?");
//! ```

/// Optimal string alignment distance between `a` and `b` (chars, case-insensitive).
pub fn distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().flat_map(char::to_lowercase).collect();
    let b: Vec<char> = b.chars().flat_map(char::to_lowercase).collect();
    let (n, m) = (a.len(), b.len());
    // three rows: i-2, i-1, i
    let mut rows = vec![vec![0usize; m + 1]; 3];
    for (j, v) in rows[1].iter_mut().enumerate() {
        *v = j;
    }
    for i in 1..=n {
        let (cur, prev, prev2) = (i % 3, (i + 2) % 3, (i + 1) % 3);
        rows[cur][0] = i;
        for j in 1..=m {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut d = (rows[prev][j] + 1)
                .min(rows[cur][j - 1] + 1)
                .min(rows[prev][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                d = d.min(rows[prev2][j - 2] + 1);
            }
            rows[cur][j] = d;
        }
    }
    if n == 0 {
        m
    } else {
        rows[n % 3][m]
    }
}

/// The known name closest to `name` under the module's rule, if any is close enough.
pub fn suggest<'a, I>(name: &str, known: I) -> Option<&'a str>
where
    I: IntoIterator<Item = &'a str>,
{
    let mut best: Option<(usize, &'a str)> = None;
    for candidate in known {
        if candidate == name {
            return None;
        }
        let (a, b) = (name.chars().count(), candidate.chars().count());
        let limit = (a.max(b) / 3).max(1);
        // the distance is at least the difference in length: no need to
        // align a name of 10^6 chars with a keyword
        if a.abs_diff(b) > limit {
            continue;
        }
        let d = distance(name, candidate);
        if d <= limit && best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, candidate));
        }
    }
    best.map(|(_, c)| c)
}

/// `"; did you mean `x`?"` for the closest known name, or `""`: appended to an error message.
pub fn did_you_mean<'a, I>(name: &str, known: I) -> String
where
    I: IntoIterator<Item = &'a str>,
{
    suggest(name, known)
        .map(|s| format!("; did you mean `{s}`?"))
        .unwrap_or_default()
}

/// At most this many names are listed in a message; the rest are counted.
pub const LISTED_NAMES: usize = 20;

/// `names` for an error message, each formatted by `show`, joined by `, `:
/// the first [`LISTED_NAMES`] and then `... and N more`, so that a spec of
/// 10^5 variables does not put all of them in every message.
pub fn listing<'a, I>(names: I, show: impl Fn(&str) -> String) -> String
where
    I: IntoIterator<Item = &'a str>,
    I::IntoIter: ExactSizeIterator,
{
    let names = names.into_iter();
    let total = names.len();
    let mut shown: Vec<String> = names.take(LISTED_NAMES).map(show).collect();
    if total > LISTED_NAMES {
        shown.push(format!("... and {} more", total - LISTED_NAMES));
    }
    shown.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_counts_edits() {
        assert_eq!(distance("", "abc"), 3);
        assert_eq!(distance("abc", ""), 3);
        assert_eq!(distance("kitten", "sitting"), 3);
        assert_eq!(distance("ab", "ba"), 1);
        assert_eq!(distance("HCD", "hcd"), 0);
    }

    #[test]
    fn suggests_only_close_names() {
        assert_eq!(
            suggest("hdc", ["unconstrained", "filter", "hcd", "rcd"]),
            Some("hcd")
        );
        assert_eq!(
            suggest("filtr", ["unconstrained", "filter", "hcd", "rcd"]),
            Some("filter")
        );
        assert_eq!(suggest("q", ["x", "y"]), Some("x")); // one edit is always allowed; first listed wins
        assert_eq!(suggest("velocity", ["x", "y", "theta"]), None);
        assert_eq!(suggest("x", ["x", "y"]), None);
        assert_eq!(did_you_mean("zzz", ["x"]), "");
    }

    #[test]
    fn long_listings_are_cut() {
        let names: Vec<String> = (0..100_000).map(|i| format!("v{i}")).collect();
        let text = listing(names.iter().map(String::as_str), |n| format!("`{n}`"));
        assert!(text.starts_with("`v0`, `v1`") && text.ends_with("`v19`, ... and 99980 more"), "{text}");
        assert_eq!(listing(["x", "y"], str::to_string), "x, y");
    }
}
