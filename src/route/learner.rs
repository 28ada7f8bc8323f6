//! What the learning routers (`rl-online`, `rl-twin`) share about their background learner:
//! the checkpoint it starts from, handing its new policies back through tract, and the router's
//! end of its replies (waited for in lockstep mode, polled otherwise).

use super::RouteError;
use super::rl::Policy;
use crate::rl::policy::PolicyNet;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, TryRecvError};

/// The burn checkpoint `dmfb train` writes beside `model` (NAME.ckpt.safetensors).
pub fn checkpoint_for(model: &Path) -> PathBuf {
    model.with_extension("ckpt.safetensors")
}

/// The checkpoint `router` learns from, beside `policy`'s file; an error names the model when
/// it is missing or the model's input is not square.
pub(super) fn learner_checkpoint(policy: &Policy, router: &str) -> Result<PathBuf, RouteError> {
    let bad = |reason: String| RouteError::Model {
        path: policy.path.display().to_string(),
        reason,
    };
    let ckpt = checkpoint_for(&policy.path);
    if !ckpt.exists() {
        return Err(bad(format!(
            "{router} learns from the burn checkpoint beside the model, and {} does not exist",
            ckpt.display()
        )));
    }
    if policy.shape.height != policy.shape.width {
        return Err(bad(format!("{router} needs a square model input")));
    }
    Ok(ckpt)
}

/// `net` exported to ONNX at `scratch` and loaded back through tract, reporting itself as the
/// model at `shown_as` (the scratch file is removed).
pub(super) fn export_policy(
    net: &PolicyNet,
    channels: usize,
    size: usize,
    scratch: &Path,
    shown_as: &Path,
) -> Result<Policy, String> {
    let result = crate::rl::export::export_onnx(net, channels, size, scratch)
        .and_then(|()| Policy::load(scratch).map_err(|e| e.to_string()))
        .map(|mut p| {
            p.path = shown_as.to_path_buf();
            p
        });
    let _ = std::fs::remove_file(scratch);
    result
}

/// The router's end of a learner's replies.
pub(super) struct Replies<T> {
    rx: Receiver<Result<T, String>>,
    lockstep: bool,
    /// A job was sent and its reply not yet taken.
    pub in_flight: bool,
}

impl<T> Replies<T> {
    /// Replies arriving on `rx`; with `lockstep`, [`Replies::take`] waits for them.
    pub fn new(rx: Receiver<Result<T, String>>, lockstep: bool) -> Self {
        Self {
            rx,
            lockstep,
            in_flight: false,
        }
    }

    /// The awaited reply if it has come (in lockstep mode: once it comes); `Ok(None)` when none
    /// is awaited or it is not there yet; the learner's error, or that it stopped.
    pub fn take(&mut self) -> Result<Option<T>, String> {
        if !self.in_flight {
            return Ok(None);
        }
        let got = if self.lockstep {
            self.rx.recv().map_err(|_| TryRecvError::Disconnected)
        } else {
            self.rx.try_recv()
        };
        let reply = match got {
            Err(TryRecvError::Empty) => return Ok(None),
            Ok(r) => r.map(Some),
            Err(TryRecvError::Disconnected) => Err("the learner thread stopped".into()),
        };
        self.in_flight = false;
        reply
    }
}
