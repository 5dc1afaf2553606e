//! The paper's four specifications, parameterised by their regions.

use crate::error::{Error, Result};
use crate::geometry::Regions;

/// One of the paper's specs with the regions in each role.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NamedSpec {
    /// `G (and_i not in(R_i))`: never enter any unsafe region.
    Avoid { unsafe_regions: Vec<String> },
    /// `G (not in(R2)) or (not in(R2) U in(R1))`: avoid R2 until R1 is reached.
    Ordered { first: String, avoid: String },
    /// `G (in(R0) -> G (not in(R0) -> G not in(R0)))`: once out of R0, never back.
    NoReturn { region: String },
    /// `G (or_i in(R_i))`: always inside at least one allowed region.
    Geofence { allowed: Vec<String> },
}

/// The names `NamedSpec::from_roles` accepts, with their roles.
pub const NAMED_SPECS: &[(&str, &str)] = &[
    ("avoid", "unsafe (list; default: every region)"),
    ("ordered", "first, avoid (one region each)"),
    ("no_return", "region (default: the only region)"),
    ("geofence", "allowed (list; default: every region)"),
];

impl NamedSpec {
    /// Builds a named spec from role assignments (`role -> region names`);
    /// roles left out take the defaults of [`NAMED_SPECS`].
    pub fn from_roles(name: &str, regions: &Regions, roles: &[(String, Vec<String>)]) -> Result<NamedSpec> {
        let allowed_roles: &[&str] = match name {
            "avoid" => &["unsafe"],
            "ordered" => &["first", "avoid"],
            "no_return" => &["region"],
            "geofence" => &["allowed"],
            _ => {
                let known: Vec<&str> = NAMED_SPECS.iter().map(|(n, _)| *n).collect();
                return Err(Error::InvalidArgument(format!(
                    "unknown named spec `{name}`; known: {}{}",
                    known.join(", "),
                    crate::suggest::did_you_mean(name, known.iter().copied())
                )));
            }
        };
        for (role, _) in roles {
            if !allowed_roles.contains(&role.as_str()) {
                return Err(Error::InvalidArgument(format!(
                    "spec `{name}` has no role `{role}`; its roles are: {}",
                    allowed_roles.join(", ")
                )));
            }
        }
        let get = |role: &str| roles.iter().find(|(r, _)| r == role).map(|(_, names)| names.clone());
        let all = || regions.names().to_vec();
        let one = |role: &str, default_single: bool| -> Result<String> {
            match get(role) {
                Some(names) if names.len() == 1 => Ok(names[0].clone()),
                Some(names) => Err(Error::InvalidArgument(format!(
                    "role `{role}` of spec `{name}` takes one region, got {}",
                    names.len()
                ))),
                None if default_single && regions.len() == 1 => Ok(regions.names()[0].clone()),
                None => Err(Error::InvalidArgument(format!(
                    "spec `{name}` needs the region of role `{role}` (e.g. {role}=\"R1\")"
                ))),
            }
        };
        let spec = match name {
            "avoid" => NamedSpec::Avoid { unsafe_regions: get("unsafe").unwrap_or_else(all) },
            "ordered" => NamedSpec::Ordered { first: one("first", false)?, avoid: one("avoid", false)? },
            "no_return" => NamedSpec::NoReturn { region: one("region", true)? },
            _ => NamedSpec::Geofence { allowed: get("allowed").unwrap_or_else(all) },
        };
        if let NamedSpec::Avoid { unsafe_regions: list } | NamedSpec::Geofence { allowed: list } = &spec {
            if list.is_empty() {
                return Err(Error::InvalidArgument(format!(
                    "spec `{name}` needs at least one region; pass regions={{...}}"
                )));
            }
        }
        Ok(spec)
    }

    /// Spec text in the spec language.
    pub fn text(&self) -> String {
        match self {
            NamedSpec::Avoid { unsafe_regions } => {
                let parts: Vec<String> = unsafe_regions.iter().map(|r| format!("not in({r})")).collect();
                format!("G ({})", parts.join(" and "))
            }
            NamedSpec::Ordered { first, avoid } => {
                format!("G (not in({avoid})) or (not in({avoid}) U in({first}))")
            }
            NamedSpec::NoReturn { region } => {
                format!("G (in({region}) -> G (not in({region}) -> G not in({region})))")
            }
            NamedSpec::Geofence { allowed } => {
                let parts: Vec<String> = allowed.iter().map(|r| format!("in({r})")).collect();
                format!("G ({})", parts.join(" or "))
            }
        }
    }
}
