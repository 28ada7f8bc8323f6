//! The `rl`, `rl-raw` and `rl-health` routers: an ONNX policy run by tract, or natively when it
//! is the Table 1 network and gives tract's outputs (`route::native`). The model is loaded
//! once (input fact, optimised, runnable); each cycle every routed droplet's observation is
//! encoded with the shared encoder (padded to the model's size with blocked cells) and the
//! droplet takes the highest-scoring legal action. `rl` and `rl-health` add a revisit guard:
//! legal moves are ranked first by how often the droplet already stood on the electrode during
//! this task (fewest first), then by the policy, so a policy that would oscillate between cells
//! walks on instead (node counting: every reachable electrode is eventually tried, so the
//! destination is reached); `rl-health` and `rl-twin` also take an equally short route that
//! keeps off electrodes that failed more often than chance explains (`suspect`, the suspect
//! guard); `rl-raw` is the bare policy. Any ONNX file with the same contract runs: one float input
//! `[1, C, H, W]` (C = 3, or 4 with the wear channel; 5 or 6 for the `marl` router's team policies), first output `[1, 4]` logits N, S, E, W (`[1, 5]` with stay for a team's policy).

use super::native::{self, NativeNet};
use super::{DropletView, RouteError, RouteView, Router, RouterKind, coordinate};
use crate::chip::{Coord, Dir, DropletId};
use crate::rl::encode::{ObsInput, ObsShape, encode};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::TractErrorContext;
use tract_onnx::tract_hir::infer::Factoid;

type Plan = Arc<TypedRunnableModel>;

/// A loaded policy.
#[derive(Clone)]
pub struct Policy {
    plan: Plan,
    /// The same network run natively, when it is the Table 1 network and agrees with tract.
    native: Option<Arc<NativeNet>>,
    /// The model's observation shape.
    pub shape: ObsShape,
    /// Where it was loaded from.
    pub path: PathBuf,
}

impl std::fmt::Debug for Policy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Policy({}, {:?})", self.path.display(), self.shape)
    }
}

/// Largest model file read: the shipped policies are well under a megabyte.
pub const MAX_MODEL_BYTES: u64 = 64 << 20;

/// Largest input height or width of a policy (chips are at most 64 a side; a policy may be
/// larger than its chip, which is padded to it).
pub const MAX_MODEL_SIDE: usize = 256;

thread_local! {
    static GUARDED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// The environment variable that keeps every policy on tract (`DMFB_TRACT_ONLY=1`), to compare
/// the native network with it or to rule it out.
pub const TRACT_ONLY_VAR: &str = "DMFB_TRACT_ONLY";

fn tract_only() -> bool {
    std::env::var_os(TRACT_ONLY_VAR).is_some_and(|v| v == "1")
}

/// Whether this thread is inside `tract_guarded`, where a panic is caught and reported as an
/// error (a panic hook can stay quiet then).
pub fn in_tract_guard() -> bool {
    GUARDED.with(std::cell::Cell::get)
}

/// Runs `f`, which hands tract an untrusted model: tract panics on some malformed files (its
/// shape arithmetic overflows), and such a panic becomes an error naming the file.
fn tract_guarded<T>(path: &Path, f: impl FnOnce() -> Result<T, RouteError>) -> Result<T, RouteError> {
    let outer = GUARDED.with(|g| g.replace(true));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    GUARDED.with(|g| g.set(outer));
    result.unwrap_or_else(|payload| {
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("a panic");
        Err(bad(
            path,
            format!("tract could not analyse it ({message}): not a usable ONNX model"),
        ))
    })
}

fn bad(path: &Path, reason: impl std::fmt::Display) -> RouteError {
    RouteError::Model {
        path: path.display().to_string(),
        reason: reason.to_string(),
    }
}

/// The model's input `[1, C, H, W]`, checked against the contract: fixed sizes, 3 to 6
/// channels, at most [`MAX_MODEL_SIDE`] a side.
fn input_shape(model: &InferenceModel, path: &Path) -> Result<ObsShape, RouteError> {
    let fact = model.input_fact(0).map_err(|e| bad(path, format!("no input: {e}")))?;
    let dims: Vec<Option<usize>> = fact
        .shape
        .dims()
        .map(|d| {
            d.concretize()
                .and_then(|x| x.as_i64().and_then(|v| usize::try_from(v).ok()))
        })
        .collect();
    let [_, c, h, w] = dims[..] else {
        return Err(bad(
            path,
            format!("input must be [1, C, H, W], found rank {}", dims.len()),
        ));
    };
    let (Some(c), Some(h), Some(w)) = (c, h, w) else {
        return Err(bad(path, "input channels, height and width must be fixed"));
    };
    if h > MAX_MODEL_SIDE || w > MAX_MODEL_SIDE {
        return Err(bad(
            path,
            format!("input is {h}x{w}; a routing policy is at most {MAX_MODEL_SIDE}x{MAX_MODEL_SIDE}"),
        ));
    }
    if !(3..=6).contains(&c) {
        return Err(bad(
            path,
            format!(
                "input has {c} channels; the contract is 3 (droplet, destination, blocked) or 4 (+ wear), 5 or 6 for a team's policy"
            ),
        ));
    }
    Ok(ObsShape {
        channels: c,
        height: h,
        width: w,
    })
}

impl Policy {
    /// Loads an ONNX policy and checks its contract.
    pub fn load(path: &Path) -> Result<Self, RouteError> {
        if !path.exists() {
            return Err(bad(path, "no such file"));
        }
        if path.is_dir() {
            return Err(bad(path, "is a directory, not an ONNX model file"));
        }
        use std::io::Read;
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_MODEL_BYTES + 1).read_to_end(&mut bytes))
            .map_err(|e| bad(path, e))?;
        if bytes.len() as u64 > MAX_MODEL_BYTES {
            return Err(bad(
                path,
                format!("larger than {MAX_MODEL_BYTES} bytes: not a routing policy"),
            ));
        }
        Self::from_bytes(&bytes, path)
    }

    /// Parses an ONNX policy from `bytes` and checks its contract; `path` names it in errors.
    /// A panic inside tract on a malformed file is an error too (see `tract_guarded`).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, RouteError> {
        tract_guarded(path, || Self::parse(bytes, path))
    }

    fn parse(bytes: &[u8], path: &Path) -> Result<Self, RouteError> {
        if bytes.trim_ascii_start().starts_with(b"{") {
            return Err(bad(
                path,
                "is JSON (a model's sidecar or a team's manifest?), not an ONNX model: pass the \
                 policy's .onnx file (a team's manifest goes to --team-model)",
            ));
        }
        // Decoded once: tract builds its model from it, and the native network reads it.
        let onnx = tract_onnx::onnx();
        let (proto, model) = onnx
            .proto_model_for_read(&mut &bytes[..])
            .context("Reading proto model")
            .and_then(|proto| {
                let model = onnx
                    .model_for_proto_model(&proto)
                    .context("Translating proto model to model")?;
                Ok((proto, model))
            })
            .map_err(|e| bad(path, format!("not a readable ONNX model: {e}")))?;
        let shape = input_shape(&model, path)?;
        let (c, h, w) = (shape.channels, shape.height, shape.width);
        let typed = model
            .with_input_fact(0, f32::fact([1, c, h, w]).into())
            .and_then(|m| m.into_typed())
            .map_err(|e| bad(path, format!("cannot prepare the model: {e}")))?;
        // One run of the model as written first: a malformed one fails here in milliseconds,
        // where tract's optimiser can spend seconds on it before the same failure.
        let zeros = Tensor::zero::<f32>(&[1, c, h, w]).map_err(|e| bad(path, e))?;
        typed
            .clone()
            .into_runnable()
            .and_then(|m| m.run(tvec!(zeros.into())))
            .map_err(|e| bad(path, format!("cannot run the model: {e}")))?;
        let plan = typed
            .into_optimized()
            .and_then(|m| m.into_runnable())
            .map_err(|e| bad(path, format!("cannot prepare the model: {e}")))?;
        let mut policy = Self {
            plan,
            native: None,
            shape,
            path: path.to_path_buf(),
        };
        policy.check_outputs()?;
        if !tract_only() {
            policy.native = native::recognise(&proto, shape)
                .ok()
                .filter(|net| policy.agrees(net))
                .map(Arc::new);
        }
        Ok(policy)
    }

    /// Whether `net` gives tract's logits and value, to within float rounding, on a few
    /// observations of the policy's shape (an empty chip and some filled ones).
    fn agrees(&self, net: &NativeNet) -> bool {
        let n = self.shape.len();
        let observations = [
            vec![0.0; n],
            (0..n).map(|i| ((i * 7919) % 13) as f32 / 12.0).collect(),
            (0..n).map(|i| f32::from(u8::from(i % 5 == 0))).collect::<Vec<f32>>(),
        ];
        observations.iter().all(|obs| match self.evaluate_tract(obs) {
            Ok((logits, value)) => {
                let (nl, nv) = net.evaluate(obs);
                let close = |a: f32, b: f32| (a - b).abs() <= 1e-3 * (1.0 + a.abs().max(b.abs()));
                nl.len() == logits.len() && nl.iter().zip(&logits).all(|(a, b)| close(*a, *b)) && close(nv, value)
            }
            Err(_) => false,
        })
    }

    /// Whether the policy's action logits are equal on every probe (a droplet in each corner,
    /// its destination across the chip): such a policy cannot tell one move from another, and
    /// its router only walks by the revisit guard.
    pub fn ignores_its_input(&self) -> bool {
        let (h, w) = (self.shape.height, self.shape.width);
        let plane = h * w;
        let probes = [(0, plane - 1), (plane - 1, 0), (w - 1, plane - w)];
        probes.iter().all(|&(at, dest)| {
            let mut obs = vec![0.0; self.shape.len()];
            obs[at] = 1.0;
            obs[plane + dest] = 1.0;
            self.logits(&obs).is_ok_and(|l| {
                let (lo, hi) = l
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), x| (a.min(*x), b.max(*x)));
                hi - lo < 1e-6
            })
        })
    }

    /// Whether decisions run natively (the Table 1 network) rather than through tract.
    pub fn is_native(&self) -> bool {
        self.native.is_some()
    }

    /// What runs the decisions, in words: `native` or `tract`.
    pub fn runtime(&self) -> &'static str {
        if self.is_native() { "native" } else { "tract" }
    }

    /// The contract's outputs on an empty chip: 4 finite logits (5 with stay for a team's policy).
    fn check_outputs(&self) -> Result<(), RouteError> {
        let logits = self.logits(&vec![0.0; self.shape.len()])?;
        let want = if self.shape.channels > 4 { 5 } else { 4 };
        if logits.len() != want {
            return Err(bad(
                &self.path,
                format!(
                    "first output has {} values; the contract is {want} action logits (N, S, E, W{})",
                    logits.len(),
                    if want == 5 { ", stay" } else { "" }
                ),
            ));
        }
        if logits.iter().any(|x| !x.is_finite()) {
            return Err(bad(
                &self.path,
                "its action logits are not finite (NaN or infinite) on an empty chip",
            ));
        }
        Ok(())
    }

    /// Action logits (N, S, E, W) for one encoded observation.
    pub fn logits(&self, obs: &[f32]) -> Result<Vec<f32>, RouteError> {
        self.evaluate(obs).map(|(l, _)| l)
    }

    /// Action logits and the state value (second output; 0 for a model without one).
    pub fn evaluate(&self, obs: &[f32]) -> Result<(Vec<f32>, f32), RouteError> {
        match &self.native {
            Some(net) if obs.len() == self.shape.len() => Ok(net.evaluate(obs)),
            _ => self.evaluate_tract(obs),
        }
    }

    /// [`Policy::evaluate`] through tract, whether or not the network also runs natively.
    pub fn evaluate_tract(&self, obs: &[f32]) -> Result<(Vec<f32>, f32), RouteError> {
        let s = self.shape;
        let fail = |e: &dyn std::fmt::Display| bad(&self.path, e);
        let input = tract_ndarray::Array4::from_shape_vec((1, s.channels, s.height, s.width), obs.to_vec())
            .map_err(|e| fail(&e))?;
        let out = self.plan.run(tvec!(Tensor::from(input).into())).map_err(|e| fail(&e))?;
        let view = out[0].to_plain_array_view::<f32>().map_err(|e| fail(&e))?;
        let value = match out.get(1) {
            Some(v) => v
                .to_plain_array_view::<f32>()
                .map_err(|e| fail(&e))?
                .iter()
                .next()
                .copied()
                .unwrap_or(0.0),
            None => 0.0,
        };
        Ok((view.iter().copied().collect(), value))
    }
}

/// How often each droplet has stood on each electrode during its current task.
#[derive(Debug, Default, Clone)]
pub struct RevisitGuard {
    seen: BTreeMap<DropletId, (Coord, BTreeMap<Coord, u32>)>,
    /// Decisions where the guard overruled the policy's first choice.
    pub overrules: u64,
}

impl RevisitGuard {
    /// Records where the routed droplets are now; a new destination starts a new task.
    pub fn observe(&mut self, droplets: &[DropletView]) {
        self.seen
            .retain(|id, (dest, _)| droplets.iter().any(|d| d.id == *id && d.dest == Some(*dest)));
        for d in droplets {
            if let Some(dest) = d.dest {
                *self
                    .seen
                    .entry(d.id)
                    .or_insert_with(|| (dest, BTreeMap::new()))
                    .1
                    .entry(d.pos)
                    .or_insert(0) += 1;
            }
        }
    }

    /// `ranked` (best first) reordered by visits this task, fewest first; the sort is stable,
    /// so equally visited moves keep the policy's order.
    pub fn order(&mut self, id: DropletId, ranked: Vec<Coord>) -> Vec<Coord> {
        let Some((_, seen)) = self.seen.get(&id) else {
            return ranked;
        };
        let mut out = ranked.clone();
        out.sort_by_key(|c| seen.get(c).copied().unwrap_or(0));
        if out.first() != ranked.first() {
            self.overrules += 1;
        }
        out
    }
}

/// Encodes droplet `d`'s observation (heading for `dest`, the other droplets' keep-out blocked)
/// into `out` at the policy's size; a chip larger than the model is an error naming `router`.
pub fn encode_droplet(
    policy: &Policy,
    router: RouterKind,
    view: &RouteView,
    d: &DropletView,
    dest: Coord,
    health: Option<&[f64]>,
    out: &mut [f32],
) -> Result<(), RouteError> {
    let (grid, shape) = (view.grid, policy.shape);
    if grid.rows() > shape.height || grid.cols() > shape.width {
        return Err(RouteError::Unavailable {
            router: router.to_string(),
            reason: format!(
                "the model {} serves chips up to {}x{}, this chip is {}x{}",
                policy.path.display(),
                shape.height,
                shape.width,
                grid.rows(),
                grid.cols()
            ),
        });
    }
    let others: Vec<Coord> = view.droplets.iter().filter(|o| o.id != d.id).map(|o| o.pos).collect();
    let input = ObsInput {
        grid,
        blocked: view.blocked,
        droplet: d.pos,
        dest,
        others: &others,
        health,
    };
    encode(&input, shape, out);
    Ok(())
}

/// The legal moves from `pos` (onto an electrode, not blocked), best logit first.
pub fn legal_by_logit(view: &RouteView, pos: Coord, logits: &[f32]) -> Vec<Coord> {
    let grid = view.grid;
    let mut ranked: Vec<(f32, Coord)> = Dir::ALL
        .iter()
        .filter_map(|dir| {
            let t = pos.step(*dir)?;
            (grid.is_electrode(t) && !view.blocked[grid.index(t)]).then_some((logits[dir.index()], t))
        })
        .collect();
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
    ranked.into_iter().map(|(_, t)| t).collect()
}

/// The router over a policy.
#[derive(Debug)]
pub struct RlRouter {
    policy: Policy,
    kind: RouterKind,
    obs: Vec<f32>,
    guard: Option<RevisitGuard>,
    /// Decisions where the suspect guard (`rl-health`, `rl-twin`) overruled the policy.
    suspect_overrules: u64,
}

impl RlRouter {
    /// A router named `rl` (3 channels) or `rl-health` (4 channels) over `policy`, with the
    /// revisit guard.
    pub fn new(policy: Policy) -> Self {
        let kind = if policy.shape.channels > 3 {
            RouterKind::RlHealth
        } else {
            RouterKind::Rl
        };
        Self {
            obs: vec![0.0; policy.shape.len()],
            policy,
            kind,
            guard: Some(RevisitGuard::default()),
            suspect_overrules: 0,
        }
    }

    /// The bare policy (`rl-raw`): the highest-scoring legal action, no revisit guard.
    pub fn raw(policy: Policy) -> Self {
        Self {
            kind: RouterKind::RlRaw,
            guard: None,
            ..Self::new(policy)
        }
    }

    /// A guarded router over `policy` reporting itself as `kind` (e.g. `rl-twin`).
    pub fn named(policy: Policy, kind: RouterKind) -> Self {
        Self {
            kind,
            ..Self::new(policy)
        }
    }

    /// Routes with `policy` from the next decision on (a fine-tuned one of the same shape); the
    /// revisit guard's memory of the open tasks is kept.
    pub fn set_policy(&mut self, policy: Policy) {
        self.obs = vec![0.0; policy.shape.len()];
        self.policy = policy;
    }

    /// Decisions where the revisit guard overruled the policy (0 for `rl-raw`).
    pub fn overrules(&self) -> u64 {
        self.guard.as_ref().map_or(0, |g| g.overrules)
    }

    /// Decisions where the suspect guard put an equally short route that keeps off the suspect
    /// electrodes before the policy's choice (`rl-health`, `rl-twin`; 0 for the others).
    pub fn suspect_overrules(&self) -> u64 {
        self.suspect_overrules
    }

    fn candidates(&mut self, view: &RouteView, d: &DropletView) -> Result<Vec<Coord>, RouteError> {
        let Some(dest) = d.dest.filter(|g| *g != d.pos) else {
            return Ok(Vec::new());
        };
        let health: Vec<f64> = (0..view.grid.len()).map(|i| view.health.mean(i)).collect();
        encode_droplet(&self.policy, self.kind, view, d, dest, Some(&health), &mut self.obs)?;
        let logits = self.policy.logits(&self.obs)?;
        let ranked = legal_by_logit(view, d.pos, &logits);
        let ranked = match self.guard.as_mut() {
            Some(g) => g.order(d.id, ranked),
            None => ranked,
        };
        if !matches!(self.kind, RouterKind::RlHealth | RouterKind::RlTwin) {
            return Ok(ranked);
        }
        let (ranked, changed) = super::suspect::prefer_clean(view, d.pos, dest, ranked);
        self.suspect_overrules += u64::from(changed);
        Ok(ranked)
    }
}

impl Router for RlRouter {
    fn kind(&self) -> RouterKind {
        self.kind
    }

    fn decide(&mut self, view: &RouteView) -> Result<Vec<Option<Coord>>, RouteError> {
        if let Some(g) = self.guard.as_mut() {
            g.observe(view.droplets);
        }
        let mut candidates = Vec::with_capacity(view.droplets.len());
        for d in view.droplets {
            let c = self.candidates(view, d)?;
            candidates.push(c);
        }
        Ok(coordinate(view.droplets, &candidates))
    }
}
