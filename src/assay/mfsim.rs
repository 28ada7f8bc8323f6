//! Import of MFSim assay graphs. The format, as MFSim documents it, is one declaration per
//! line: `NODE (id, TYPE, …)` with TYPE one of DISPENSE (fluid, volume, name), MIX (droplets,
//! seconds, name), SPLIT (droplets, seconds, name), HEAT (seconds, name), DETECT (droplets,
//! seconds, name), STORAGE (…), OUTPUT (sink, name), and `EDGE (from, to)` for a droplet
//! passing from one node to the next; `//` starts a comment and a `DAGNAME (…)` line names the
//! assay. Each node becomes protocol steps: a mix of several droplets is merges then a mix, a
//! heat an incubation on a heater, an output into "waste" a waste step; seconds become cycles
//! of the chip's cycle time.

use super::AssayError;
use crate::profile::{Profile, ReservoirKind};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One parsed node.
#[derive(Debug, Clone, PartialEq)]
struct Node {
    id: u64,
    kind: String,
    args: Vec<String>,
    line: usize,
}

/// The graph: nodes by id, and edges in file order.
#[derive(Debug, Default)]
struct Dag {
    name: String,
    nodes: BTreeMap<u64, Node>,
    edges: Vec<(u64, u64)>,
}

/// Most nodes an imported graph may have (MFSim's published assays have a few hundred).
pub const MAX_NODES: usize = 10_000;

/// An imported graph: the protocol TOML and what of the graph it could not map.
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// The protocol, as TOML.
    pub toml: String,
    /// What the protocol leaves out, one line each (also written atop the TOML as comments).
    pub notes: Vec<String>,
}

/// Converts the MFSim graph in `text` (from `file`) into protocol TOML for `profile`'s chip.
pub fn import(text: &str, file: &str, profile: &Profile) -> Result<Imported, AssayError> {
    let dag = parse(text, file)?;
    let notes = unmapped(&dag);
    let order = topological(&dag, file)?;
    let mut w = Writer {
        file,
        profile,
        out: String::new(),
        made: BTreeMap::new(),
        used: BTreeMap::new(),
        in_edges: BTreeMap::new(),
    };
    for &(a, b) in &dag.edges {
        w.in_edges.entry(b).or_default().push(a);
    }
    let _ = writeln!(
        w.out,
        "# Imported from {file} (MFSim assay graph) by dmfb assay import."
    );
    for note in &notes {
        let _ = writeln!(w.out, "# not mapped: {note}");
    }
    let _ = writeln!(w.out, "name = {}", quote(&dag.name));
    for id in order {
        w.node(&dag.nodes[&id])?;
    }
    Ok(Imported { toml: w.out, notes })
}

/// What the graph says that a protocol cannot: DISPENSE volumes (a chip dispenses one unit
/// droplet at a time; metering several units is not modelled).
fn unmapped(dag: &Dag) -> Vec<String> {
    let mut volumes: Vec<&str> = dag
        .nodes
        .values()
        .filter(|n| n.kind == "DISPENSE")
        .filter_map(|n| n.args.get(1).map(String::as_str))
        .collect();
    volumes.sort_unstable();
    volumes.dedup();
    if volumes.is_empty() {
        return Vec::new();
    }
    vec![format!(
        "DISPENSE volumes ({}): each dispense makes one unit droplet",
        volumes.join(", ")
    )]
}

fn err(file: &str, line: usize, reason: impl Into<String>) -> AssayError {
    AssayError::file(file, format!("line {line}: {}", reason.into()))
}

fn parse(text: &str, file: &str) -> Result<Dag, AssayError> {
    let mut dag = Dag {
        name: "imported assay".into(),
        ..Dag::default()
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let l = raw.split("//").next().unwrap_or("").trim();
        if l.is_empty() {
            continue;
        }
        let (head, rest) = l.split_once('(').ok_or_else(|| {
            err(
                file,
                line,
                format!("'{}' is not NODE (…) or EDGE (…)", crate::profile::shown(l)),
            )
        })?;
        let body = rest
            .strip_suffix(')')
            .ok_or_else(|| err(file, line, "missing ')' at the end"))?;
        let args: Vec<String> = body.split(',').map(|a| a.trim().to_string()).collect();
        match head.trim().to_ascii_uppercase().as_str() {
            "DAGNAME" => dag.name = args.join(", "),
            "NODE" => {
                if dag.nodes.len() >= MAX_NODES {
                    return Err(err(
                        file,
                        line,
                        format!("more than {MAX_NODES} nodes: larger than any assay dmfb can run"),
                    ));
                }
                let node = node(&args, line, file)?;
                if dag.nodes.insert(node.id, node).is_some() {
                    return Err(err(file, line, format!("node {} is declared twice", args[0])));
                }
            }
            "EDGE" => {
                let ids: Vec<u64> = args.iter().map(|a| number(a, line, file)).collect::<Result<_, _>>()?;
                let [a, b] = ids[..] else {
                    return Err(err(file, line, "EDGE takes two node ids"));
                };
                dag.edges.push((a, b));
            }
            other => {
                let other = crate::profile::shown(other);
                return Err(err(file, line, format!("'{other}' is not NODE, EDGE or DAGNAME")));
            }
        }
    }
    if dag.nodes.is_empty() {
        return Err(AssayError::file(file, "no NODE lines: not an MFSim assay graph"));
    }
    for &(a, b) in &dag.edges {
        if !dag.nodes.contains_key(&a) || !dag.nodes.contains_key(&b) {
            return Err(AssayError::file(
                file,
                format!("EDGE ({a}, {b}) names a node that is not declared"),
            ));
        }
    }
    Ok(dag)
}

fn number(a: &str, line: usize, file: &str) -> Result<u64, AssayError> {
    a.parse()
        .map_err(|_| err(file, line, format!("'{}' is not a node id", crate::profile::shown(a))))
}

fn node(args: &[String], line: usize, file: &str) -> Result<Node, AssayError> {
    let [id, kind, rest @ ..] = args else {
        return Err(err(file, line, "NODE needs at least (id, TYPE)"));
    };
    Ok(Node {
        id: number(id, line, file)?,
        kind: kind.to_ascii_uppercase(),
        args: rest.to_vec(),
        line,
    })
}

/// The nodes in dependency order (Kahn, lowest id first among the ready), in time linear in
/// the graph (a heap of the ready nodes, each node's out-edges listed once).
fn topological(dag: &Dag, file: &str) -> Result<Vec<u64>, AssayError> {
    use std::cmp::Reverse;
    let mut indegree: BTreeMap<u64, usize> = dag.nodes.keys().map(|&k| (k, 0)).collect();
    let mut out_edges: BTreeMap<u64, Vec<u64>> = BTreeMap::new();
    for &(a, b) in &dag.edges {
        *indegree.entry(b).or_default() += 1;
        out_edges.entry(a).or_default().push(b);
    }
    let mut ready: std::collections::BinaryHeap<Reverse<u64>> = indegree
        .iter()
        .filter(|(_, d)| **d == 0)
        .map(|(&k, _)| Reverse(k))
        .collect();
    let mut order = Vec::with_capacity(indegree.len());
    while let Some(Reverse(next)) = ready.pop() {
        order.push(next);
        for b in out_edges.get(&next).into_iter().flatten() {
            if let Some(d) = indegree.get_mut(b) {
                *d -= 1;
                if *d == 0 {
                    ready.push(Reverse(*b));
                }
            }
        }
    }
    if order.len() < indegree.len() {
        let done: std::collections::BTreeSet<u64> = order.iter().copied().collect();
        let ids: Vec<String> = indegree
            .keys()
            .filter(|k| !done.contains(k))
            .take(20)
            .map(u64::to_string)
            .collect();
        return Err(AssayError::file(
            file,
            format!("the graph has a cycle through nodes {}", ids.join(", ")),
        ));
    }
    Ok(order)
}

/// Writes steps node by node, tracking which droplet each edge carries.
struct Writer<'a> {
    file: &'a str,
    profile: &'a Profile,
    out: String,
    /// The droplets each node made, in the order its out-edges take them.
    made: BTreeMap<u64, Vec<String>>,
    /// How many of a node's droplets later nodes have taken.
    used: BTreeMap<u64, usize>,
    /// Each node's in-edges' sources, in the file's order.
    in_edges: BTreeMap<u64, Vec<u64>>,
}

impl Writer<'_> {
    fn step(&mut self, fields: &[(&str, String)]) {
        self.out.push_str("\n[[steps]]\n");
        for (k, v) in fields {
            let _ = writeln!(self.out, "{k} = {v}");
        }
    }

    /// The droplets flowing into `n`, one per in-edge.
    fn inputs(&mut self, n: &Node) -> Result<Vec<String>, AssayError> {
        let mut names = Vec::new();
        let sources = self.in_edges.get(&n.id).cloned().unwrap_or_default();
        for a in sources {
            let k = self.used.entry(a).or_default();
            let name = self.made.get(&a).and_then(|m| m.get(*k)).cloned();
            *k += 1;
            names.push(name.ok_or_else(|| {
                err(
                    self.file,
                    n.line,
                    format!("node {a} has no droplet left for node {}", n.id),
                )
            })?);
        }
        Ok(names)
    }

    fn cycles(&self, n: &Node, arg: Option<&String>) -> Result<u64, AssayError> {
        let secs: f64 = arg
            .ok_or_else(|| err(self.file, n.line, format!("{} needs its time in seconds", n.kind)))?
            .parse()
            .map_err(|_| err(self.file, n.line, format!("{}: the time is not a number", n.kind)))?;
        if !secs.is_finite() || secs < 0.0 {
            return Err(err(
                self.file,
                n.line,
                "the time must be a non-negative number of seconds",
            ));
        }
        let cycle_s = self.profile.drive.cycle_ms.max(1) as f64 / 1000.0;
        Ok(((secs / cycle_s).ceil() as u64).max(1))
    }

    fn node(&mut self, n: &Node) -> Result<(), AssayError> {
        let inputs = self.inputs(n)?;
        let me = format!("n{}", n.id);
        let made = match n.kind.as_str() {
            "DISPENSE" => self.dispense(n, &me)?,
            "MIX" => self.mix(n, inputs, &me)?,
            "SPLIT" => self.split(n, inputs, &me)?,
            "HEAT" | "DETECT" | "STORAGE" | "STORE" => self.in_place(n, inputs)?,
            "OUTPUT" | "WASTE" => self.output(n, inputs)?,
            other => {
                return Err(err(
                    self.file,
                    n.line,
                    format!("node type '{}' is not one dmfb can run", crate::profile::shown(other)),
                ));
            }
        };
        self.made.insert(n.id, made);
        Ok(())
    }

    fn one(&self, n: &Node, inputs: Vec<String>) -> Result<String, AssayError> {
        match <[String; 1]>::try_from(inputs) {
            Ok([d]) => Ok(d),
            Err(v) => Err(err(
                self.file,
                n.line,
                format!("{} node {} takes one droplet, it gets {}", n.kind, n.id, v.len()),
            )),
        }
    }

    fn dispense(&mut self, n: &Node, me: &str) -> Result<Vec<String>, AssayError> {
        let fluid = n
            .args
            .first()
            .ok_or_else(|| err(self.file, n.line, "DISPENSE needs its fluid"))?;
        let p = self.profile;
        let known =
            (0..p.reservoirs.len()).any(|r| p.dispenses(r) && p.reservoirs[r].reagent.eq_ignore_ascii_case(fluid));
        if !known {
            let held: Vec<&str> = p
                .reservoirs
                .iter()
                .filter(|r| r.kind == ReservoirKind::Source)
                .map(|r| r.reagent.as_str())
                .collect();
            return Err(err(
                self.file,
                n.line,
                format!(
                    "fluid '{fluid}' is in no reservoir of {} (it holds: {})",
                    p.name,
                    held.join(", ")
                ),
            ));
        }
        self.step(&[("op", quote("dispense")), ("reagent", quote(fluid)), ("as", quote(me))]);
        Ok(vec![me.to_string()])
    }

    fn mix(&mut self, n: &Node, inputs: Vec<String>, me: &str) -> Result<Vec<String>, AssayError> {
        let cycles = self.cycles(n, n.args.get(1))?;
        let mut it = inputs.into_iter();
        let mut acc = it
            .next()
            .ok_or_else(|| err(self.file, n.line, "MIX has no droplet coming in"))?;
        let rest: Vec<String> = it.collect();
        for (k, d) in rest.iter().enumerate() {
            let name = if k + 1 == rest.len() {
                me.to_string()
            } else {
                format!("{me}_{}", k + 1)
            };
            let list = format!("[{}, {}]", quote(&acc), quote(d));
            self.step(&[("op", quote("merge")), ("droplets", list), ("as", quote(&name))]);
            acc = name;
        }
        self.step(&[
            ("op", quote("mix")),
            ("droplet", quote(&acc)),
            ("cycles", cycles.to_string()),
        ]);
        Ok(vec![acc])
    }

    fn split(&mut self, n: &Node, inputs: Vec<String>, me: &str) -> Result<Vec<String>, AssayError> {
        if n.args.first().is_some_and(|k| k != "2") {
            return Err(err(self.file, n.line, "dmfb splits into two droplets only"));
        }
        let d = self.one(n, inputs)?;
        let halves = [format!("{me}a"), format!("{me}b")];
        let names = format!("[{}, {}]", quote(&halves[0]), quote(&halves[1]));
        self.step(&[("op", quote("split")), ("droplet", quote(&d)), ("as", names)]);
        Ok(halves.to_vec())
    }

    fn in_place(&mut self, n: &Node, inputs: Vec<String>) -> Result<Vec<String>, AssayError> {
        let d = self.one(n, inputs)?;
        match n.kind.as_str() {
            "HEAT" => {
                let cycles = self.cycles(n, n.args.first())?;
                self.step(&[
                    ("op", quote("incubate")),
                    ("droplet", quote(&d)),
                    ("cycles", cycles.to_string()),
                    ("heater", "true".into()),
                ]);
            }
            "DETECT" => {
                let cycles = self.cycles(n, n.args.get(1))?;
                self.step(&[
                    ("op", quote("detect")),
                    ("droplet", quote(&d)),
                    ("cycles", cycles.to_string()),
                ]);
            }
            _ => self.step(&[
                ("op", quote("incubate")),
                ("droplet", quote(&d)),
                ("cycles", "1".into()),
            ]),
        }
        Ok(vec![d])
    }

    fn output(&mut self, n: &Node, inputs: Vec<String>) -> Result<Vec<String>, AssayError> {
        let d = self.one(n, inputs)?;
        let sink = n.args.first().map(String::as_str).unwrap_or("waste");
        let p = self.profile;
        let named = p.reservoir_index(sink);
        let first_sink = p.reservoirs.iter().position(|r| r.kind == ReservoirKind::Sink);
        match (sink.eq_ignore_ascii_case("waste"), named.or(first_sink)) {
            (true, None) => self.step(&[("op", quote("waste")), ("droplet", quote(&d))]),
            (_, Some(r)) => {
                let id = &p.reservoirs[r].id;
                self.step(&[
                    ("op", quote("output")),
                    ("droplet", quote(&d)),
                    ("reservoir", quote(id)),
                ]);
            }
            (false, None) => {
                return Err(err(
                    self.file,
                    n.line,
                    format!("output '{sink}': chip {} has no sink reservoir", p.name),
                ));
            }
        }
        Ok(Vec::new())
    }
}

/// A TOML basic string.
fn quote(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}
