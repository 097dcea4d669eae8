//! Asking for CUDA with a library that has no CUDA provider (the CPU wheel) falls back to the CPU
//! and still runs. Its own test binary, so that this process's one runtime is built for CUDA.

mod common;

use common::{manifest, runtime_with};
use ort::ep::ExecutionProvider;
use russ_infer::{ExecutionProviderKind, InferParams, Model};

#[test]
fn cuda_without_a_cuda_library_falls_back_to_cpu() {
    let params = InferParams {
        execution_provider: ExecutionProviderKind::Cuda,
        ..InferParams::default()
    };
    let runtime = runtime_with(&params);
    let cuda_in_library = ort::ep::CUDA::is_available().unwrap();
    let expected = if cuda_in_library {
        ExecutionProviderKind::Cuda
    } else {
        ExecutionProviderKind::Cpu
    };
    assert_eq!(runtime.execution_provider(), expected);
    let manifest = manifest();
    let mut model =
        Model::load(&runtime, &manifest, "estimator-lite").unwrap_or_else(|e| panic!("{e}"));
    let history = vec![0.0_f32; 64 * 64 * 64];
    let mut attention = vec![f32::NAN; 64 * 64];
    model
        .run(&[&history, &history], &mut [&mut attention])
        .unwrap();
    assert!(attention.iter().all(|v| (0.0..=1.0).contains(v)));
}
