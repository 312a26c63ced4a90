//! libtorch is found and loads without LD_LIBRARY_PATH (build.rs sets the rpath).

#[test]
fn tensor_arithmetic_runs_on_the_cpu() {
    let a = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
    let b = (&a * 2.0).sum(tch::Kind::Float);
    assert_eq!(b.double_value(&[]), 12.0);
    assert!(
        std::env::var_os("LD_LIBRARY_PATH").is_none_or(|p| !p.to_string_lossy().contains("torch"))
    );
}
