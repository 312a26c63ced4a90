//! libtorch is found and loads without LD_LIBRARY_PATH: build.rs sets the rpath.

#[test]
fn tensor_arithmetic_runs_on_the_cpu() {
    let a = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
    let b = (&a * 2.0).sum(tch::Kind::Float);
    assert_eq!(b.double_value(&[]), 12.0);
}

/// `cargo test` puts the native library directories on LD_LIBRARY_PATH; a user's binary has no
/// such help. Run the test above again in a process without it.
#[test]
fn loads_through_the_rpath_alone() {
    let exe = std::env::current_exe().expect("test binary path");
    let out = std::process::Command::new(exe)
        .args([
            "--exact",
            "tensor_arithmetic_runs_on_the_cpu",
            "--test-threads",
            "1",
        ])
        .env_remove("LD_LIBRARY_PATH")
        .output()
        .expect("test binary runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("1 passed"),
        "without LD_LIBRARY_PATH: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
