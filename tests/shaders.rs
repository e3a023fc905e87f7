//! Every embedded WGSL kernel family (and each specialisation of one) parses and validates
//! with naga.

#[test]
fn every_shader_validates_with_naga() {
    assert!(!cssc::gpu::kernels::SHADERS.is_empty());
    for (name, src) in cssc::gpu::kernels::all_sources() {
        if let Err(e) = cssc::gpu::kernels::validate(name, &src) {
            panic!("shader {name} fails naga validation:\n{e}");
        }
    }
}

#[test]
fn every_shader_file_is_embedded() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    for (sub, list, what) in [
        ("", cssc::gpu::kernels::SHADERS, "SHADERS"),
        ("include", cssc::gpu::kernels::INCLUDES, "INCLUDES"),
    ] {
        for entry in std::fs::read_dir(dir.join(sub)).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                continue;
            }
            let stem = path.file_stem().unwrap().to_string_lossy().to_string();
            assert!(
                list.iter().any(|(n, _)| *n == stem),
                "{} is not embedded in gpu::kernels::{what}",
                path.display()
            );
        }
    }
}
