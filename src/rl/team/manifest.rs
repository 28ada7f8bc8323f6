//! A team's manifest: the JSON file that names a multi-agent model's ONNX policies (one per
//! agent, or one shared), how many agents and which scheme, its score and the command that
//! trained it. The `marl` router loads a team through it.

use super::train::Scheme;
use crate::rl::TrainError;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What a team manifest holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamManifest {
    /// The router that runs the team (`marl`).
    pub kind: String,
    /// Droplets the team was trained to route at once.
    pub agents: usize,
    /// How the agents share policies.
    pub scheme: Scheme,
    /// Largest chip side the team serves.
    pub board_size: usize,
    /// `[1, C, H, W]` of every policy.
    pub input_shape: [usize; 4],
    /// Channel meanings, in order.
    pub channels: Vec<String>,
    /// What each policy's first output holds.
    pub outputs: String,
    /// The ONNX files, relative to the manifest: agent k acts with `policies[k]` (concurrent) or
    /// every agent with `policies[0]` (shared).
    pub policies: Vec<String>,
    /// Joint environment steps trained.
    pub steps: u64,
    /// Share of held-out healthy games in which every droplet arrived (greedy policies).
    pub success: f64,
    /// Mean makespan / the game's lower bound over those games (none when no game completed).
    pub makespan_ratio: Option<f64>,
    /// The command that trained it (the curve CSV beside holds the team scores).
    pub command: String,
}

/// The files of a team's run, all beside its manifest `STEM.json`.
#[derive(Debug, Clone)]
pub struct TeamFiles {
    /// The manifest.
    pub manifest: PathBuf,
    /// The learning curve.
    pub curve: PathBuf,
    stem: PathBuf,
}

impl TeamFiles {
    /// The files of the team whose manifest is `manifest`.
    pub fn beside(manifest: &Path) -> Self {
        let stem = manifest.with_extension("");
        Self {
            manifest: manifest.to_path_buf(),
            curve: stem.with_extension("curve.csv"),
            stem,
        }
    }

    fn name(&self, policy: usize, scheme: Scheme, ext: &str) -> PathBuf {
        let who = match scheme {
            Scheme::Concurrent => format!("agent{policy}"),
            Scheme::Shared => "shared".to_string(),
        };
        let mut s = self.stem.clone().into_os_string();
        s.push(format!(".{who}.{ext}"));
        PathBuf::from(s)
    }

    /// The ONNX file of policy `policy`.
    pub fn onnx(&self, policy: usize, scheme: Scheme) -> PathBuf {
        self.name(policy, scheme, "onnx")
    }

    /// The checkpoint of policy `policy`.
    pub fn checkpoint(&self, policy: usize, scheme: Scheme) -> PathBuf {
        self.name(policy, scheme, "ckpt.safetensors")
    }
}

/// Channel names of a team observation with `channels` channels.
pub fn team_channel_names(channels: usize) -> Vec<String> {
    let mut v: Vec<String> = [
        "droplet",
        "destination",
        "blocked (with the other droplets' 3x3 keep-out)",
        "other droplets",
        "other droplets' destinations",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    if channels > 5 {
        v.push("wear (1 - estimated health)".into());
    }
    v
}

impl TeamManifest {
    /// Reads and checks a manifest of `kind` (the router's name that runs it); the error says
    /// what is wrong.
    pub fn load(path: &Path, kind: &str) -> Result<Self, TrainError> {
        let bad = |reason: String| TrainError::Manifest {
            path: path.to_path_buf(),
            reason,
        };
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                return Err(bad(
                    "not a team manifest: not a text file (an ONNX policy? pass the team's .json manifest)".into(),
                ));
            }
            Err(e) => return Err(TrainError::io(path)(e)),
        };
        let m: Self = serde_json::from_str(&text).map_err(|e| bad(format!("not a team manifest: {e}")))?;
        if m.kind != kind {
            return Err(bad(format!("kind is {:?}, expected {kind:?}", m.kind)));
        }
        if !(1..=8).contains(&m.agents) {
            return Err(bad(format!("agents = {} (must be 1 to 8)", m.agents)));
        }
        let want = m.scheme.policies(m.agents);
        if m.policies.len() != want {
            return Err(bad(format!(
                "{} policies listed; a {:?} team of {} agents has {want}",
                m.policies.len(),
                m.scheme,
                m.agents
            )));
        }
        Ok(m)
    }

    /// The ONNX files, resolved against the manifest's folder.
    pub fn policy_paths(&self, manifest: &Path) -> Vec<PathBuf> {
        let dir = manifest.parent().unwrap_or(Path::new(""));
        self.policies.iter().map(|p| dir.join(p)).collect()
    }
}
