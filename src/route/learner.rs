//! The one background learner of the learning routers (`rl-online`, `rl-twin`): it owns the
//! thread, the jobs sent and the replies awaited (waited for in lockstep mode, polled
//! otherwise), whether learning is on, and the statistics the console shows; plus the checkpoint
//! a learner starts from and the hand-back of a new policy through tract.

use super::rl::Policy;
use super::{LearningStats, RouteError, RouterKind};
use crate::rl::TrainError;
use crate::rl::policy::PolicyNet;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};

/// Why a learner could not give back an update.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// Training, checkpoint loading or export failed.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// The exported policy could not be loaded back through tract.
    #[error(transparent)]
    Reload(#[from] RouteError),
    /// An update failed (its weights not finite, or its export failed) and was discarded: the
    /// learner goes on from the weights before it and the router keeps its current policy.
    #[error("update discarded ({0}); routing goes on with the policy before it")]
    Discarded(String),
}

/// Gives back `net` exported, or discards a failed update: the trainer returns to `before` (its
/// optimiser's moments afresh) and the reply says why.
pub(super) fn export_or_discard(
    trainer: &mut crate::rl::ppo::Trainer,
    before: PolicyNet,
    export: impl FnOnce(&PolicyNet) -> Result<Policy, LearnError>,
) -> Result<Policy, LearnError> {
    export(trainer.model()).map_err(|e| {
        trainer.set_model(before);
        LearnError::Discarded(e.to_string())
    })
}

/// What a learner thread answers for each job.
pub type Reply<R> = Result<R, LearnError>;

/// The burn checkpoint `dmfb train` writes beside `model` (NAME.ckpt.safetensors).
pub fn checkpoint_for(model: &Path) -> PathBuf {
    model.with_extension("ckpt.safetensors")
}

/// The checkpoint `router` learns from, beside `policy`'s file; an error names the model when
/// it is missing or the model's input is not square.
pub(super) fn learner_checkpoint(policy: &Policy, router: RouterKind) -> Result<PathBuf, RouteError> {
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
) -> Result<Policy, LearnError> {
    let result = crate::rl::export::export_onnx(net, channels, size, scratch)
        .map_err(LearnError::from)
        .and_then(|()| Policy::load(scratch).map_err(LearnError::from))
        .map(|mut p| {
            p.path = shown_as.to_path_buf();
            p
        });
    let _ = std::fs::remove_file(scratch);
    result
}

/// A learning router's background learner, taking jobs `J` and answering with updates `R`.
pub(super) struct Learner<J, R> {
    router: RouterKind,
    jobs: Option<Sender<J>>,
    replies: Receiver<Reply<R>>,
    lockstep: bool,
    in_flight: bool,
    /// What learning has done, for the console and the reports.
    pub stats: LearningStats,
}

impl<J: Send + 'static, R: Send + 'static> Learner<J, R> {
    /// Starts `work` on its own thread for `router`; it reads jobs and sends one reply per job,
    /// and ends when the router (the learner) is dropped. With `lockstep`, [`Learner::take`]
    /// waits for each reply.
    pub fn spawn(
        router: RouterKind,
        lockstep: bool,
        work: impl FnOnce(Receiver<J>, Sender<Reply<R>>) + Send + 'static,
    ) -> Result<Self, RouteError> {
        let (jobs, job_rx) = channel();
        let (reply_tx, replies) = channel();
        std::thread::Builder::new()
            .name(format!("dmfb-{router}"))
            .spawn(move || work(job_rx, reply_tx))
            .map_err(|e| RouteError::Learner {
                router,
                reason: format!("cannot start the learner thread: {e}"),
            })?;
        Ok(Self {
            router,
            jobs: Some(jobs),
            replies,
            lockstep,
            in_flight: false,
            stats: LearningStats {
                enabled: true,
                ..LearningStats::default()
            },
        })
    }

    /// Whether learning is on.
    pub fn enabled(&self) -> bool {
        self.stats.enabled
    }

    /// Turns learning on or off (an update in flight is still taken in).
    pub fn set_enabled(&mut self, on: bool) {
        self.stats.enabled = on;
    }

    /// Whether a job was sent and its reply not yet taken.
    pub fn busy(&self) -> bool {
        self.in_flight
    }

    /// Whether the learner can take a job: it is running and not busy.
    pub fn ready(&self) -> bool {
        self.jobs.is_some() && !self.in_flight
    }

    /// Sends a job; false when the learner is busy or has stopped.
    pub fn send(&mut self, job: J) -> bool {
        if self.in_flight {
            return false;
        }
        let Some(tx) = &self.jobs else { return false };
        if tx.send(job).is_ok() {
            self.in_flight = true;
        } else {
            self.jobs = None;
        }
        self.in_flight
    }

    /// The awaited update if it has come (in lockstep mode: once it comes), counted in the
    /// statistics; `Ok(None)` when none is awaited, it is not there yet, or it was discarded
    /// (counted). A failed or stopped learner is an error, after which it takes no more jobs.
    pub fn take(&mut self) -> Result<Option<R>, RouteError> {
        if !self.in_flight {
            return Ok(None);
        }
        let got = if self.lockstep {
            self.replies.recv().map_err(|_| TryRecvError::Disconnected)
        } else {
            self.replies.try_recv()
        };
        let reason = match got {
            Err(TryRecvError::Empty) => return Ok(None),
            Ok(Ok(update)) => {
                self.in_flight = false;
                self.stats.updates += 1;
                return Ok(Some(update));
            }
            Ok(Err(LearnError::Discarded(_))) => {
                self.in_flight = false;
                self.stats.discarded += 1;
                return Ok(None);
            }
            Ok(Err(e)) => e.to_string(),
            Err(TryRecvError::Disconnected) => "the learner thread stopped".to_string(),
        };
        self.in_flight = false;
        self.jobs = None;
        Err(RouteError::Learner {
            router: self.router,
            reason,
        })
    }
}
