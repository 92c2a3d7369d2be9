//! Changing a loaded scenario before a run: the command line's typed overrides
//! ([`Overrides`]) and any field by its dotted path ([`Scenario::with_values`], what the Python
//! bindings' `Scenario.replace` calls). Either way the result is validated as a file is, so an
//! impossible value is an error naming the field.

use super::Scenario;
use crate::control::Deadline;
use crate::error::Error;
use crate::sim::VisionMode;
use serde_json::Value;

/// The overrides `pvfc simulate` and `pvfc solve` take on the command line (every `None` keeps
/// the scenario's value).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// `duration` (s).
    pub duration: Option<f64>,
    /// `rhc.horizon` T (s).
    pub horizon: Option<f64>,
    /// `rhc.steps` N.
    pub steps: Option<usize>,
    /// `weights.rho` ρ.
    pub rho: Option<f64>,
    /// `rhc.kmax`.
    pub kmax: Option<usize>,
    /// `rhc.zeta` ζ (s⁻¹).
    pub zeta: Option<f64>,
    /// `rhc.deadline`.
    pub deadline: Option<Deadline>,
    /// `vision`.
    pub vision: Option<VisionMode>,
    /// `rhc.initial_solve.random_starts`.
    pub random_starts: Option<usize>,
    /// `rhc.initial_solve.seed`.
    pub seed: Option<u64>,
    /// Sets `rhc.initial_solve.require_minimum` (never clears it).
    pub require_minimum: bool,
}

impl Overrides {
    /// Writes the overrides into `s` and validates the result (errors name the field).
    pub fn apply(&self, s: &mut Scenario) -> Result<(), Error> {
        if let Some(v) = self.duration {
            s.duration = v;
        }
        if let Some(v) = self.horizon {
            s.rhc.horizon = v;
        }
        if let Some(v) = self.steps {
            s.rhc.steps = v;
        }
        if let Some(v) = self.rho {
            s.weights.rho = v;
        }
        if let Some(v) = self.kmax {
            s.rhc.kmax = v;
        }
        if let Some(v) = self.zeta {
            s.rhc.zeta = Some(v);
        }
        if let Some(v) = self.deadline {
            s.rhc.deadline = v;
        }
        if let Some(v) = self.vision {
            s.vision = v;
        }
        let init = &mut s.rhc.initial_solve;
        if let Some(v) = self.random_starts {
            init.random_starts = v;
        }
        if let Some(v) = self.seed {
            init.seed = v;
        }
        init.require_minimum |= self.require_minimum;
        s.validate()
    }
}

impl Scenario {
    /// The scenario as a JSON value with the TOML file's structure (tables are objects, keys
    /// the file's keys).
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).unwrap_or(Value::Null)
    }

    /// Parses a scenario from the JSON form of [`Scenario::to_json`], strictly (unknown keys,
    /// missing fields and wrong types are errors), and validates it.
    pub fn from_json(value: Value, source_name: &str) -> Result<Self, Error> {
        let s: Scenario = serde_json::from_value(value).map_err(|e| Error::ScenarioParse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        s.validate()?;
        Ok(s)
    }

    /// A copy with the fields named by dotted paths (`"rhc.horizon"`, `"initial.q"`,
    /// `"arm.limits.torque"`) set to these values, validated as a whole as a file is. A path
    /// that names no field, a value of the wrong type, and an impossible value are each an
    /// [`Error::Invalid`] naming the field.
    pub fn with_values(&self, values: &[(String, Value)]) -> Result<Self, Error> {
        let mut root = self.to_json();
        for (path, value) in values {
            set_path(&mut root, path, value.clone())?;
        }
        let s: Scenario = serde_json::from_value(root).map_err(|e| {
            let field = match values {
                [(path, _)] => path.clone(),
                _ => values
                    .iter()
                    .map(|(p, _)| p.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            };
            Error::invalid(field, e.to_string())
        })?;
        s.validate()?;
        Ok(s)
    }
}

/// Sets `root.<path>` to `value`. Every table on the way must exist (a missing optional table,
/// such as `friction`, is created); the last key may be new, and the strict parse that follows
/// rejects it if the table has no such field.
fn set_path(root: &mut Value, path: &str, value: Value) -> Result<(), Error> {
    let keys: Vec<&str> = path.split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err(Error::invalid(path, "is not a dotted field path"));
    }
    let mut node = root;
    for (i, key) in keys.iter().enumerate() {
        let here = keys[..=i].join(".");
        let table = match node {
            Value::Object(map) => map,
            _ => {
                return Err(Error::invalid(
                    path,
                    format!("`{}` is a value, not a table", keys[..i].join(".")),
                ))
            }
        };
        if i + 1 == keys.len() {
            table.insert((*key).to_string(), value);
            return Ok(());
        }
        let next = table
            .entry((*key).to_string())
            .or_insert_with(|| Value::Object(Default::default()));
        if next.is_null() {
            *next = Value::Object(Default::default());
        }
        if !next.is_object() {
            return Err(Error::invalid(
                path,
                format!("`{here}` is a value, not a table"),
            ));
        }
        node = next;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::EMBEDDED;

    #[test]
    fn every_embedded_scenario_survives_the_json_round_trip() {
        for (name, text) in EMBEDDED {
            let s = Scenario::from_toml(text, name).expect("embedded scenario is valid");
            let back = Scenario::from_json(s.to_json(), name).expect("round trip parses");
            assert_eq!(back, s, "{name} changed in the JSON round trip");
        }
    }

    #[test]
    fn a_dotted_path_sets_the_field_and_validates() {
        let s = Scenario::load("paper-sim").expect("embedded");
        let t = s
            .with_values(&[("rhc.horizon".into(), Value::from(0.5))])
            .expect("a valid horizon");
        assert_eq!(t.rhc.horizon, 0.5);
        assert_eq!(s.rhc.horizon, 0.02, "the original is unchanged");
        let steps = s
            .with_values(&[("rhc.steps".into(), Value::from(8))])
            .expect("an integer");
        assert_eq!(steps.rhc.steps, 8);
    }

    #[test]
    fn bad_overrides_name_the_field() {
        let s = Scenario::load("paper-sim").expect("embedded");
        let field_of = |path: &str, v: Value| match s.with_values(&[(path.into(), v)]) {
            Err(Error::Invalid { field, message }) => (field, message),
            other => panic!("{path}: expected Error::Invalid, got {other:?}"),
        };
        let (field, _) = field_of("rhc.horizon", Value::from(-1.0));
        assert_eq!(field, "rhc.horizon");
        let (field, message) = field_of("rhc.horizn", Value::from(1.0));
        assert_eq!(field, "rhc.horizn");
        assert!(message.contains("unknown field"), "{message}");
        let (field, message) = field_of("rhc.steps", Value::from("many"));
        assert_eq!(field, "rhc.steps");
        assert!(message.contains("invalid type"), "{message}");
        let (field, _) = field_of("duration.x", Value::from(1.0));
        assert_eq!(field, "duration.x");
    }

    #[test]
    fn the_command_line_overrides_are_validated() {
        let mut s = Scenario::load("paper-sim").expect("embedded");
        let o = Overrides {
            duration: Some(0.5),
            horizon: Some(0.1),
            ..Overrides::default()
        };
        o.apply(&mut s).expect("valid");
        assert_eq!((s.duration, s.rhc.horizon), (0.5, 0.1));
        let bad = Overrides {
            duration: Some(-1.0),
            ..Overrides::default()
        };
        match bad.apply(&mut s) {
            Err(Error::Invalid { field, .. }) => assert_eq!(field, "duration"),
            other => panic!("expected an error naming `duration`, got {other:?}"),
        }
    }
}
