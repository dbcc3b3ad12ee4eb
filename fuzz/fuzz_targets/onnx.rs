//! Any bytes as an ONNX model (`storey_perceive::onnx::Model::from_bytes`); a model that
//! loads and takes an input of at most 4096 values is run on zeros: an error or a tensor
//! whose values match its shape, never a panic, a hang or an allocation past the limits.
#![no_main]
use libfuzzer_sys::fuzz_target;
use storey_perceive::onnx::{Model, Tensor};

fuzz_target!(|data: &[u8]| {
    let Ok(model) = Model::from_bytes(data, "fuzz") else { return };
    let shape: Vec<usize> = model.input_shape().iter().map(|d| d.unwrap_or(1)).collect();
    let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    let Some(n) = n.filter(|&n| n <= 4096) else { return };
    if let Ok(out) = model.run(Tensor { shape, data: vec![0.0; n] }) {
        assert_eq!(out.shape.iter().product::<usize>(), out.data.len());
    }
});
