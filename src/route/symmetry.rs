//! A policy's logits averaged over the eight symmetries of a square chip image: the network
//! asked the same question turned and mirrored, its answers turned back.

use super::RouteError;
use super::rl::Policy;
use crate::rl::symmetry::Symmetry;

/// The policy's four move logits for `obs`, each the mean over the eight symmetries of the logit
/// the network gives that move in the turned image (a fifth, stay, is averaged unturned). The
/// whole image is turned, so the chip should fill it, as the held-out tasks of the model's size do;
/// a policy of non-square input is an error.
pub fn symmetric_logits(policy: &Policy, obs: &[f32]) -> Result<Vec<f32>, RouteError> {
    let shape = policy.shape;
    if shape.height != shape.width || obs.len() != shape.len() {
        return Err(RouteError::Model {
            path: policy.path.display().to_string(),
            reason: format!(
                "takes {}x{} images: only a square one has eight symmetries (an observation of {} values)",
                shape.height,
                shape.width,
                obs.len()
            ),
        });
    }
    let mut turned = vec![0f32; obs.len()];
    let mut sum: Vec<f32> = Vec::new();
    for sym in Symmetry::ALL {
        sym.apply(shape, obs, &mut turned);
        let logits = policy.logits(&turned)?;
        if sum.is_empty() {
            sum = vec![0.0; logits.len()];
        }
        for (a, total) in sum.iter_mut().enumerate() {
            *total += logits[if a < 4 { sym.action(a) } else { a }];
        }
    }
    Ok(sum.into_iter().map(|x| x / 8.0).collect())
}
