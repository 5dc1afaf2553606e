//! The core's structured arguments read from their JSON form, the one a
//! binding hands over (a Python dict or list converted as it is, floats
//! that JSON cannot hold as the strings "inf", "-inf" and "nan"): regions,
//! declared variable ranges and a unicycle's action table. Each reader says
//! what is wrong and how to fix it; the bindings only convert.

use serde_json::Value;

use crate::error::{Error, Result};
use crate::geometry::{Regions, Shape};
use crate::model::Primitive;
use crate::suggest::did_you_mean;

/// A number, or one of the strings a binding writes for the floats JSON lacks.
pub fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => crate::floats::from_text(s),
        _ => None,
    }
}

/// What kind of value `v` is, for messages.
fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "None",
        Value::Bool(_) => "a bool",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "a dict",
    }
}

/// Regions from a dict name -> region (`None`: no regions).
pub fn regions(value: &Value) -> Result<Regions> {
    let mut out = Regions::new();
    match value {
        Value::Null => {}
        Value::Object(entries) => {
            for (name, shape) in entries {
                out.insert(name, region(name, shape)?)?;
            }
        }
        _ => return Err(Error::WrongType("regions must be a dict mapping names to region dicts, or None".into())),
    }
    Ok(out)
}

/// One region: `{"type": "box", "min": [x0, y0], "max": [x1, y1]}`,
/// `{"type": "circle", "center": [x, y], "radius": r}` or
/// `{"type": "polygon", "vertices": [[x, y], ...]}`.
pub fn region(name: &str, value: &Value) -> Result<Shape> {
    let bad = |message: String| Error::Region { name: name.to_string(), message };
    let Value::Object(dict) = value else {
        return Err(bad("a region is a dict such as {\"type\": \"box\", \"min\": [x0, y0], \"max\": [x1, y1]}".into()));
    };
    let get = |key: &str| dict.get(key).ok_or_else(|| bad(format!("missing key `{key}`")));
    let pair = |v: &Value| match v.as_array().map(|a| a.iter().map(number).collect::<Option<Vec<f64>>>()) {
        Some(Some(p)) if p.len() == 2 => Some([p[0], p[1]]),
        _ => None,
    };
    let point = |key: &str| pair(get(key)?).ok_or_else(|| bad(format!("`{key}` must be two numbers [x, y]")));
    let kind = get("type")?.as_str().ok_or_else(|| bad("`type` must be a string".into()))?;
    let keys: &[&str] = match kind {
        "box" => &["type", "min", "max"],
        "circle" => &["type", "center", "radius"],
        "polygon" => &["type", "vertices"],
        other => return Err(bad(format!("unknown region type `{other}`; use \"box\", \"circle\" or \"polygon\""))),
    };
    if let Some(key) = dict.keys().find(|k| !keys.contains(&k.as_str())) {
        return Err(bad(format!(
            "unknown key `{key}` for a {kind} (its keys are {}){}",
            keys.join(", "),
            did_you_mean(key, keys.iter().copied())
        )));
    }
    match kind {
        "box" => Ok(Shape::Box { min: point("min")?, max: point("max")? }),
        "circle" => Ok(Shape::Circle { center: point("center")?, radius: number(get("radius")?).ok_or_else(|| bad("`radius` must be a number".into()))? }),
        _ => {
            let vertices = get("vertices")?.as_array().and_then(|vs| vs.iter().map(pair).collect::<Option<Vec<_>>>());
            Ok(Shape::Polygon { vertices: vertices.ok_or_else(|| bad("`vertices` must be a list of [x, y] pairs".into()))? })
        }
    }
}

/// A region's JSON form (what [`region`] reads).
pub fn region_value(shape: &Shape) -> Value {
    let pair = |p: &[f64; 2]| serde_json::json!([p[0], p[1]]);
    match shape {
        Shape::Box { min, max } => serde_json::json!({"type": "box", "min": pair(min), "max": pair(max)}),
        Shape::Circle { center, radius } => serde_json::json!({"type": "circle", "center": pair(center), "radius": radius}),
        Shape::Polygon { vertices } => serde_json::json!({"type": "polygon", "vertices": vertices.iter().map(pair).collect::<Vec<_>>()}),
    }
}

/// Declared variable ranges from a dict `name -> (lo, hi)`, a side `None`
/// for unbounded (`None`: no ranges).
pub fn ranges(value: &Value) -> Result<Option<Vec<(String, f64, f64)>>> {
    let entries = match value {
        Value::Null => return Ok(None),
        Value::Object(entries) => entries,
        other => {
            return Err(Error::WrongType(format!(
                "ranges must be a dict of variable name -> (lo, hi), e.g. {{\"x\": (-2.4, 2.4)}}, got {}",
                kind(other)
            )))
        }
    };
    let side = |v: &Value, name: &str, default: f64| match v {
        Value::Null => Ok(default),
        v => number(v).ok_or_else(|| Error::WrongType(format!("ranges[{name:?}]: a bound is a number or None (unbounded), got {v}"))),
    };
    let mut out = Vec::with_capacity(entries.len());
    for (name, pair) in entries {
        match pair.as_array().map(Vec::as_slice) {
            Some([lo, hi]) => out.push((name.clone(), side(lo, name, f64::NEG_INFINITY)?, side(hi, name, f64::INFINITY)?)),
            _ => return Err(Error::WrongType(format!("ranges[{name:?}] must be a pair (lo, hi), got {pair}"))),
        }
    }
    Ok(Some(out))
}

const ACTION_HINT: &str = "each action is a dict {\"name\": str, \"forward\": float, \"lateral\": float, \"turn\": float}";

/// What a unicycle without its table is told.
pub const NEEDS_TABLE: &str = "Unicycle needs its action table: actions=[{\"name\": \"move_ahead\", \"forward\": 0.25}, \
     {\"name\": \"rotate_left\", \"turn\": 0.52}, ...] (one dict per action: name, forward and lateral in metres, turn in \
     radians; missing numbers are 0). SafeNav's is safedec_env.nav.envs.actions.ACTIONS";

/// A unicycle's action table: a list of dicts `{"name": str, "forward": m,
/// "lateral": m, "turn": rad}` (missing numbers are 0).
pub fn action_table(value: &Value) -> Result<Vec<Primitive>> {
    match value {
        Value::Array(items) => items.iter().enumerate().map(|(i, item)| action(i, item)).collect(),
        Value::Object(_) => Err(Error::WrongType("actions must be a list of dicts, not a single dict".into())),
        Value::Null => Err(Error::InvalidArgument(NEEDS_TABLE.into())),
        other => Err(Error::InvalidArgument(format!("{NEEDS_TABLE} (got {other})"))),
    }
}

fn action(i: usize, item: &Value) -> Result<Primitive> {
    let Value::Object(dict) = item else {
        return Err(Error::WrongType(format!("action {i} is not a dict; {ACTION_HINT}")));
    };
    if let Some(key) = dict.keys().find(|k| !["name", "forward", "lateral", "turn"].contains(&k.as_str())) {
        return Err(Error::InvalidArgument(format!("action {i}: unknown key `{key}`; {ACTION_HINT} (turn in radians)")));
    }
    let name = match dict.get("name") {
        None => return Err(Error::InvalidArgument(format!("action {i} has no \"name\"; {ACTION_HINT}"))),
        Some(Value::String(name)) => name.clone(),
        Some(_) => return Err(Error::WrongType(format!("action {i}: \"name\" must be a string"))),
    };
    let amount = |key: &str| match dict.get(key) {
        None => Ok(0.0),
        Some(v) => number(v).ok_or_else(|| Error::WrongType(format!("action {i} (`{name}`): \"{key}\" must be a number"))),
    };
    Ok(Primitive::new(name.clone(), amount("forward")?, amount("lateral")?, amount("turn")?))
}

/// An action table's JSON form (what [`action_table`] reads).
pub fn action_table_value(actions: &[Primitive]) -> Value {
    Value::Array(
        actions.iter().map(|p| serde_json::json!({"name": p.name, "forward": p.forward, "lateral": p.lateral, "turn": p.turn})).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_region_reads_back_its_own_form_and_names_what_is_wrong() {
        for shape in [
            Shape::Box { min: [0.0, -1.0], max: [2.0, 1.5] },
            Shape::Circle { center: [0.5, 0.25], radius: 0.3 },
            Shape::Polygon { vertices: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]] },
        ] {
            assert_eq!(region("R", &region_value(&shape)).unwrap(), shape);
        }
        let message = |v: Value| region("R", &v).unwrap_err().to_string();
        assert!(message(json!({"type": "box", "min": [0, 0], "mx": [1, 1]})).contains("unknown key `mx`"));
        assert!(message(json!({"type": "box", "min": [0, 0]})).contains("missing key `max`"));
        assert!(message(json!({"type": "tri"})).contains("unknown region type `tri`"));
        assert!(message(json!({"type": "circle", "center": [0, 0, 0], "radius": 1})).contains("`center` must be two numbers"));
    }

    #[test]
    fn ranges_keep_their_order_and_unbounded_sides() {
        let read = ranges(&json!({"y": [null, 2.0], "x": ["-inf", 1]})).unwrap().unwrap();
        assert_eq!(read, vec![("y".to_string(), f64::NEG_INFINITY, 2.0), ("x".to_string(), f64::NEG_INFINITY, 1.0)]);
        assert!(matches!(ranges(&json!([["x", 0, 1]])), Err(Error::WrongType(_))));
        assert!(matches!(ranges(&json!({"x": 3})), Err(Error::WrongType(_))));
        assert_eq!(ranges(&Value::Null).unwrap(), None);
    }

    #[test]
    fn an_action_table_reads_back_its_own_form() {
        let table = vec![Primitive::new("ahead", 0.25, 0.0, 0.0), Primitive::new("left", 0.0, 0.1, 0.5)];
        assert_eq!(action_table(&action_table_value(&table)).unwrap(), table);
        assert!(action_table(&json!([{"name": "a", "angle": 1.0}])).unwrap_err().to_string().contains("unknown key `angle`"));
        assert!(matches!(action_table(&json!({"name": "a"})), Err(Error::WrongType(_))));
        assert!(action_table(&Value::Null).unwrap_err().to_string().contains("needs its action table"));
    }
}
