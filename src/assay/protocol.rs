//! The protocol file: a TOML list of steps in the bench's words (dispense, merge, mix, split,
//! wash, incubate, detect, output, waste) over named droplets; parsed step by step so that every
//! error names the file, the step and the key.

use super::AssayError;
use crate::profile::is_bidi_control;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The largest protocol file read.
pub const MAX_PROTOCOL_BYTES: u64 = 1 << 20;
/// The most steps a protocol may have.
pub const MAX_STEPS: usize = 10_000;
/// The most cycles one mix, incubation or detection may take.
pub const MAX_STEP_CYCLES: u64 = 100_000;

/// A parsed protocol (not yet checked against a chip).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Protocol {
    /// Its name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// The reservoir that takes waste unless a step names another.
    pub waste: Option<String>,
    /// The steps, in file order.
    pub steps: Vec<Step>,
    /// Where it was read from.
    pub file: String,
}

/// One step: what it does and an optional label for the console and the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    /// Shown beside the step (e.g. "capture complex + sample").
    pub label: Option<String>,
    /// The operation.
    pub op: Op,
}

/// An operation on named droplets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Op {
    /// A unit droplet from a reservoir holding `reagent` (or from the reservoir named).
    Dispense {
        /// The reagent wanted (any source reservoir that holds it).
        #[serde(default)]
        reagent: Option<String>,
        /// Or this reservoir, by id.
        #[serde(default)]
        reservoir: Option<String>,
        /// The new droplet's name.
        #[serde(rename = "as")]
        name: String,
    },
    /// Two droplets brought together into one.
    Merge {
        /// The two droplets.
        droplets: Vec<String>,
        /// The merged droplet's name.
        #[serde(rename = "as")]
        name: String,
    },
    /// A droplet shuttled round a mixer's loop for `cycles` cycles.
    Mix {
        /// The droplet.
        droplet: String,
        /// Cycles of shuttling.
        cycles: u64,
    },
    /// A droplet pulled apart into two of half its volume.
    Split {
        /// The droplet.
        droplet: String,
        /// The two halves' names.
        #[serde(rename = "as")]
        names: Vec<String>,
    },
    /// A magnetic wash: the droplet split on a magnet zone; the half with the beads goes on as
    /// `as`, the supernatant goes to waste.
    Wash {
        /// The droplet with the beads.
        droplet: String,
        /// The washed beads' name.
        #[serde(rename = "as")]
        name: String,
        /// The reservoir that takes the supernatant (default: the protocol's `waste`).
        #[serde(default)]
        waste: Option<String>,
    },
    /// A droplet held still for `cycles` cycles, on a heater when asked.
    Incubate {
        /// The droplet.
        droplet: String,
        /// Cycles to hold.
        cycles: u64,
        /// Hold it on a heater module.
        #[serde(default)]
        heater: bool,
        /// Keep the electrode beneath it energised while it waits.
        #[serde(default)]
        energised: bool,
    },
    /// A droplet dwelling on a detector for `cycles` cycles; the reading is reported.
    Detect {
        /// The droplet.
        droplet: String,
        /// Cycles to dwell.
        cycles: u64,
        /// The reagent whose share the simulated detector reports (default: all shares).
        #[serde(default)]
        measure: Option<String>,
    },
    /// A droplet routed into a reservoir as the product.
    Output {
        /// The droplet.
        droplet: String,
        /// The reservoir that collects it.
        reservoir: String,
    },
    /// A droplet routed into the waste reservoir.
    Waste {
        /// The droplet.
        droplet: String,
        /// The reservoir (default: the protocol's `waste`).
        #[serde(default)]
        reservoir: Option<String>,
    },
}

impl Op {
    /// The operation's name as written in a protocol.
    pub fn name(&self) -> &'static str {
        match self {
            Op::Dispense { .. } => "dispense",
            Op::Merge { .. } => "merge",
            Op::Mix { .. } => "mix",
            Op::Split { .. } => "split",
            Op::Wash { .. } => "wash",
            Op::Incubate { .. } => "incubate",
            Op::Detect { .. } => "detect",
            Op::Output { .. } => "output",
            Op::Waste { .. } => "waste",
        }
    }

    /// The droplets the step takes, in order.
    pub fn inputs(&self) -> Vec<&str> {
        match self {
            Op::Dispense { .. } => Vec::new(),
            Op::Merge { droplets, .. } => droplets.iter().map(String::as_str).collect(),
            Op::Mix { droplet, .. }
            | Op::Split { droplet, .. }
            | Op::Wash { droplet, .. }
            | Op::Incubate { droplet, .. }
            | Op::Detect { droplet, .. }
            | Op::Output { droplet, .. }
            | Op::Waste { droplet, .. } => vec![droplet],
        }
    }

    /// The new droplet names the step makes (in-place steps make none).
    pub fn outputs(&self) -> Vec<&str> {
        match self {
            Op::Dispense { name, .. } | Op::Merge { name, .. } | Op::Wash { name, .. } => vec![name],
            Op::Split { names, .. } => names.iter().map(String::as_str).collect(),
            _ => Vec::new(),
        }
    }

    /// Whether the step ends its input droplets (they go on under new names or leave the chip).
    pub fn consumes(&self) -> bool {
        matches!(
            self,
            Op::Merge { .. } | Op::Split { .. } | Op::Wash { .. } | Op::Output { .. } | Op::Waste { .. }
        )
    }
}

/// The file's top level, with the steps kept raw so each parses on its own.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    waste: Option<String>,
    #[serde(default)]
    steps: Vec<toml::Table>,
}

impl Protocol {
    /// Reads and parses a protocol file.
    pub fn load(path: &Path) -> Result<Protocol, AssayError> {
        use std::io::Read;
        let file = path.display().to_string();
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_PROTOCOL_BYTES + 1).read_to_end(&mut bytes))
            .map_err(|e| AssayError::Io {
                file: file.clone(),
                reason: e.to_string(),
            })?;
        if bytes.len() as u64 > MAX_PROTOCOL_BYTES {
            return Err(AssayError::file(
                &file,
                format!("larger than {MAX_PROTOCOL_BYTES} bytes: not a protocol"),
            ));
        }
        let text = String::from_utf8(bytes).map_err(|e| AssayError::file(&file, format!("not UTF-8 text: {e}")))?;
        Self::from_toml(&text, &file)
    }

    /// Parses protocol text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Protocol, AssayError> {
        let top: File = toml::from_str(text).map_err(|e| AssayError::file(file, short(&e.to_string())))?;
        if top.steps.is_empty() {
            return Err(AssayError::file(
                file,
                "no [[steps]]: a protocol needs at least one step",
            ));
        }
        if top.steps.len() > MAX_STEPS {
            return Err(AssayError::file(
                file,
                format!("{} steps, at most {MAX_STEPS}", top.steps.len()),
            ));
        }
        for (key, text) in [
            ("name", &top.name),
            ("waste", top.waste.as_ref().unwrap_or(&String::new())),
        ] {
            if has_controls(text) {
                return Err(AssayError::file(file, format!("{key}: {CONTROLS}")));
            }
        }
        if top
            .description
            .chars()
            .any(|c| c != '\n' && (c.is_control() || is_bidi_control(c)))
        {
            return Err(AssayError::file(file, format!("description: {CONTROLS}")));
        }
        let steps = top
            .steps
            .into_iter()
            .enumerate()
            .map(|(i, t)| parse_step(t, file, i + 1))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Protocol {
            name: top.name,
            description: top.description,
            waste: top.waste,
            steps,
            file: file.to_string(),
        })
    }
}

/// Why a name with control characters is refused.
const CONTROLS: &str = "must not contain control characters (terminal escapes, bidirectional overrides)";

/// Whether `text` holds a control character or a bidirectional control, which would reach the
/// operator's terminal raw when the name is printed.
fn has_controls(text: &str) -> bool {
    text.chars().any(|c| c.is_control() || is_bidi_control(c))
}

/// Whether a step's value (text, or a list of texts) holds such characters.
fn value_has_controls(v: &toml::Value) -> bool {
    match v {
        toml::Value::String(s) => has_controls(s),
        toml::Value::Array(a) => a.iter().any(value_has_controls),
        _ => false,
    }
}

/// One `[[steps]]` table: its `label`, then the operation by its `op`.
fn parse_step(mut t: toml::Table, file: &str, n: usize) -> Result<Step, AssayError> {
    let op_name = t.get("op").and_then(|v| v.as_str()).unwrap_or("?").to_string();
    let fail = |key: &str, reason: String| AssayError::Step {
        file: file.to_string(),
        step: n,
        op: op_name.clone(),
        key: key.to_string(),
        reason,
    };
    let label = match t.remove("label") {
        None => None,
        Some(toml::Value::String(s)) => Some(s),
        Some(v) => return Err(fail("label", format!("must be text, not {}", v.type_str()))),
    };
    if !t.contains_key("op") {
        return Err(fail(
            "op",
            "missing: say what the step does (dispense, merge, mix, split, wash, incubate, detect, output, waste)"
                .into(),
        ));
    }
    if let Some(key) = label.as_deref().filter(|l| has_controls(l)).map(|_| "label") {
        return Err(fail(key, CONTROLS.into()));
    }
    for (key, value) in &t {
        if value_has_controls(value) {
            return Err(fail(key, CONTROLS.into()));
        }
        let want = expected_type(&op_name, key);
        if value.type_str() != want && (want != "any") {
            return Err(fail(
                key,
                format!("must be {}, not {}", article(want), value.type_str()),
            ));
        }
        if let Some(n) = value.as_integer().filter(|n| key == "cycles" && *n < 1) {
            return Err(fail(key, format!("{n}: must be between 1 and {MAX_STEP_CYCLES}")));
        }
    }
    let op = Op::deserialize(toml::Value::Table(t)).map_err(|e| {
        let msg = short(&e.to_string());
        let key = if msg.contains("unknown variant") {
            "op".to_string()
        } else {
            key_of(&msg).unwrap_or("op").to_string()
        };
        fail(&key, msg)
    })?;
    Ok(Step { label, op })
}

/// The TOML type a key of operation `op` takes (`any` for keys the operation does not know:
/// the parser names those).
fn expected_type(op: &str, key: &str) -> &'static str {
    match (op, key) {
        (_, "cycles") => "integer",
        (_, "heater" | "energised") => "boolean",
        ("merge", "droplets") | ("split", "as") => "array",
        (_, "op" | "as" | "droplet" | "reagent" | "reservoir" | "waste" | "measure") => "string",
        _ => "any",
    }
}

fn article(t: &str) -> String {
    match t {
        "integer" | "array" => format!("an {t}"),
        "boolean" | "string" => format!("a {t}"),
        _ => t.to_string(),
    }
}

/// The key a serde message is about (`unknown field `x``, `missing field `x``), if it says.
fn key_of(msg: &str) -> Option<&str> {
    let start = msg.find('`')? + 1;
    let len = msg[start..].find('`')?;
    Some(&msg[start..start + len])
}

/// A parser message on one line, at most 300 characters.
fn short(msg: &str) -> String {
    let one: String = msg.split_whitespace().collect::<Vec<_>>().join(" ");
    if one.chars().count() > 300 {
        one.chars().take(300).collect::<String>() + " …"
    } else {
        one
    }
}
