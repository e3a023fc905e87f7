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

/// Every kernel handle names an entry point its family (and each specialisation of it)
/// declares, and every entry point of every family has its handle.
#[test]
fn kernel_handles_are_exactly_the_entry_points() {
    use cssc::gpu::kernels::{self, ALL, VARIANTS};
    let mut seen = std::collections::BTreeSet::new();
    for k in ALL {
        let sources = std::iter::once(k.family()).chain(
            VARIANTS
                .iter()
                .filter(|v| v.family == k.family())
                .map(|v| v.name),
        );
        for family in sources {
            let entries = kernels::entry_points(&kernels::source(family));
            assert!(
                entries.iter().any(|e| e == k.entry()),
                "{k}: {family} has no entry point {}",
                k.entry()
            );
        }
        seen.insert((k.family(), k.entry()));
    }
    for (family, src) in kernels::SHADERS {
        for e in kernels::entry_points(&kernels::source(family)) {
            assert!(
                seen.iter().any(|(f, x)| f == family && *x == e),
                "{family}::{e} has no handle (build.rs writes them from the sources)"
            );
        }
        assert!(!src.is_empty());
    }
}
