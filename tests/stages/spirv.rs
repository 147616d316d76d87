//! `hdma shaders --spirv DIR` writes valid SPIR-V for every kernel (checked with `spirv-val`
//! when it is installed: Debian package spirv-tools).
use std::process::Command;

#[test]
fn every_kernel_has_valid_spirv() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(crate::common::hdma_exe())
        .args(["shaders", "--spirv", dir.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let files: Vec<_> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(String::from)
        .collect();
    assert_eq!(files.len(), hdma::gpu::kernels::Kernel::ALL.len());
    let has_val = Command::new("spirv-val").arg("--version").output().is_ok();
    if !has_val {
        eprintln!(
            "spirv-val not installed (apt-get install spirv-tools): checking the header only"
        );
    }
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        assert!(bytes.len() > 20 && bytes.len() % 4 == 0, "{f}");
        assert_eq!(
            u32::from_le_bytes(bytes[0..4].try_into().unwrap()),
            0x0723_0203,
            "{f}: SPIR-V magic"
        );
        if has_val {
            let v = Command::new("spirv-val")
                .args(["--target-env", "vulkan1.1", f])
                .output()
                .unwrap();
            assert!(
                v.status.success(),
                "{f}: {}{}",
                String::from_utf8_lossy(&v.stdout),
                String::from_utf8_lossy(&v.stderr)
            );
        }
    }
    // Existing files are not replaced without --force.
    let again = Command::new(crate::common::hdma_exe())
        .args(["shaders", "--spirv", dir.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!again.status.success());
}
