//! A trainer's checkpoint files: the network's weights as safetensors with the step count
//! beside them (each written whole, so a run killed mid-write keeps the last one), resuming from
//! them, and warm-starting a network's convolutions from a single-droplet checkpoint.

use super::TrainError;
use super::policy::PolicyNet;
use super::ppo::Trainer;
use std::path::Path;

/// Weights and biases of the Table 1 network's six convolutions.
const CONV_TENSORS: usize = 12;

/// Units of the hidden layer of the network saved in `checkpoint` (0: none).
pub fn checkpoint_hidden_units(checkpoint: &Path) -> Result<usize, TrainError> {
    use burn_store::{ModuleStore, SafetensorsStore};
    let mut store = SafetensorsStore::from_file(checkpoint);
    let tensor = store
        .get_tensor("hidden.weight")
        .map_err(|e| TrainError::LoadCheckpoint {
            path: checkpoint.to_path_buf(),
            reason: format!("{e:?}"),
        })?;
    Ok(tensor.and_then(|t| t.shape.get(1).copied()).unwrap_or(0))
}

impl Trainer {
    /// Loads weights from a safetensors checkpoint; returns the steps recorded beside it.
    pub fn resume(&mut self, checkpoint: &Path) -> Result<u64, TrainError> {
        use burn_store::{ModuleSnapshot, SafetensorsStore};
        let fail = |reason: String| TrainError::LoadCheckpoint {
            path: checkpoint.to_path_buf(),
            reason,
        };
        // The checkpoint's network is the one continued: with or without a hidden layer, and
        // of its width (a run, the online learner and the twins resume whatever was trained).
        let units = checkpoint_hidden_units(checkpoint)?;
        if units != self.model.hidden_units() {
            let (channels, size, actions) = (self.spec.channels, self.spec.size, self.model.actions());
            self.spec.hidden = units;
            self.set_model(PolicyNet::with_layout(channels, size, actions, units, 0, &self.device));
        }
        let mut store = SafetensorsStore::from_file(checkpoint);
        let applied = self.model.load_from(&mut store).map_err(|e| fail(format!("{e:?}")))?;
        // Tensors this network has no place for: a checkpoint of another network, refused.
        if let Some(extra) = applied.unused.first() {
            return Err(fail(format!(
                "holds tensor {extra}, which this network has no place for"
            )));
        }
        let steps_file = checkpoint.with_extension("steps");
        let steps = std::fs::read_to_string(&steps_file)
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(0);
        self.steps_done = steps;
        Ok(steps)
    }

    /// Starts the network's six convolutions from a single-droplet checkpoint of the same
    /// channels and any chip side (they do not depend on it); the two heads, whose width does,
    /// keep their fresh weights.
    pub fn warm_start_convolutions(&mut self, checkpoint: &Path) -> Result<(), TrainError> {
        use burn_store::{ModuleSnapshot, SafetensorsStore};
        let fail = |reason: String| TrainError::LoadCheckpoint {
            path: checkpoint.to_path_buf(),
            reason,
        };
        if !checkpoint.is_file() {
            return Err(fail("no such checkpoint file".into()));
        }
        let mut store = SafetensorsStore::from_file(checkpoint)
            .with_regex(r"^c[1-6]\.")
            .allow_partial(true);
        let mut model = self.model.clone();
        let channels = self.spec.channels;
        let applied = model
            .load_from(&mut store)
            .map_err(|e| fail(format!("not the convolutions of a {channels}-channel policy: {e}")))?;
        if !applied.errors.is_empty() || applied.applied.len() != CONV_TENSORS {
            return Err(fail(format!(
                "not the convolutions of a {channels}-channel policy: {} of {CONV_TENSORS} tensors loaded{}",
                applied.applied.len(),
                applied.errors.first().map(|e| format!(" ({e:?})")).unwrap_or_default()
            )));
        }
        self.set_model(model);
        Ok(())
    }

    /// Writes a safetensors checkpoint and the step count beside it, each whole (a run killed
    /// while writing leaves the previous checkpoint to resume from).
    pub fn checkpoint(&self, path: &Path) -> Result<(), TrainError> {
        use burn_store::{ModuleSnapshot, SafetensorsStore};
        crate::files::write_via(path, |tmp| {
            let mut store = SafetensorsStore::from_file(tmp).overwrite(true);
            self.model
                .save_into(&mut store)
                .map_err(|e| std::io::Error::other(format!("{e:?}")))
        })
        .map_err(|e| TrainError::SaveCheckpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let steps = path.with_extension("steps");
        crate::files::write_via(&steps, |tmp| std::fs::write(tmp, self.steps_done.to_string()))
            .map_err(TrainError::io(steps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::ppo::test_trainer;
    use burn::prelude::*;
    use burn::tensor::TensorData;

    #[test]
    fn a_resumed_network_is_the_checkpoints_with_its_hidden_layer() {
        let dir = std::env::temp_dir().join(format!("dmfb-hidden-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("wide.ckpt.safetensors");
        let mut wide = test_trainer(None);
        wide.spec.hidden = 16;
        wide.model = PolicyNet::with_hidden(3, 5, 16, 9, &wide.device);
        wide.checkpoint(&path).expect("save");
        let mut same = test_trainer(None);
        same.spec.hidden = 16;
        same.model = PolicyNet::with_hidden(3, 5, 16, 1, &same.device);
        same.resume(&path).expect("the same layout resumes");
        assert_eq!(same.model().hidden_units(), 16);
        assert_eq!(checkpoint_hidden_units(&path).expect("read"), 16);
        // A network of another layout takes the checkpoint's: the same weights, the same logits.
        let obs = vec![0.5f32; 3 * 25];
        let logits = |t: &Trainer| -> Vec<f32> {
            let x = Tensor::<4>::from_data(TensorData::new(obs.clone(), [1, 3, 5, 5]), &t.device);
            t.model().forward(x).0.into_data().try_into_vec().unwrap_or_default()
        };
        for other in [0, 32] {
            let mut t = test_trainer(None);
            t.model = PolicyNet::with_hidden(3, 5, other, 1, &t.device);
            t.resume(&path).expect("resumes as the checkpoint's layout");
            assert_eq!((t.model().hidden_units(), t.spec.hidden), (16, 16));
            assert_eq!(logits(&t), logits(&wide));
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
