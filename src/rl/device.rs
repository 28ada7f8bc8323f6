//! Where the learning side's tensors live: the training device (burn-flex on the CPU, or
//! libtorch's CPU with the `train-tch` feature, with autodiff), the plain device its inference
//! runs on, and flat vectors in and out of tensors.

use burn::prelude::*;
use burn::tensor::TensorData;

/// The device training runs on: [`infer_device`] with autodiff.
pub fn train_device() -> Device {
    infer_device().autodiff()
}

/// The device the training model's inference runs on: burn-flex on the CPU, or libtorch's CPU
/// with the `train-tch` feature.
pub fn infer_device() -> Device {
    #[cfg(feature = "train-tch")]
    #[allow(deprecated)] // burn 0.22 marks its libtorch backend deprecated; it is measured here
    return Device::libtorch();
    #[cfg(not(feature = "train-tch"))]
    Device::flex()
}

/// A rank-4 tensor of `data` in `shape` on `device`.
pub(crate) fn tensor4(data: Vec<f32>, shape: [usize; 4], device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

/// A rank-2 tensor of `data` in `shape` on `device`.
pub(crate) fn tensor2(data: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

/// A tensor's values, flat (empty if they are not f32).
pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap_or_default()
}
