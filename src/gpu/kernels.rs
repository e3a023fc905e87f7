//! Embedded WGSL kernels and the per-context pipeline cache.
//!
//! Each file in `shaders/` is one kernel family; [`SHADERS`] embeds them all so the binary needs
//! no files at run time, and a test validates every one with naga. Pipelines use the layout naga
//! derives from the entry point, are built on first use (per set of values of the family's
//! pipeline-overridable constants, [`Constants`]) and then reused for the context's life.

use super::GpuContext;
use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

// The generated table (build.rs): `SHADERS`, `INCLUDES`, and per family a module of
// [`Kernel`] handles, one per entry point (`kernels::splat::SPLAT`), and `ALL`.
include!(concat!(env!("OUT_DIR"), "/kernels.rs"));

/// A kernel: an entry point of a family, or of a [`Specialisation`] of one. Handles are made only
/// by the generated table, so every handle names an entry point that its family has (the tests
/// check each against naga's view of the source).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Kernel {
    family: &'static str,
    entry: &'static str,
}

impl Kernel {
    const fn new(family: &'static str, entry: &'static str) -> Kernel {
        Kernel { family, entry }
    }

    /// The family (or specialisation) whose source holds it.
    pub fn family(self) -> &'static str {
        self.family
    }

    pub fn entry(self) -> &'static str {
        self.entry
    }

    /// The same entry point in specialisation `s` of its family.
    pub fn specialised(self, s: &'static Specialisation) -> Kernel {
        assert_eq!(
            s.family, self.family,
            "{} specialises {}, not {}",
            s.name, s.family, self.family
        );
        Kernel {
            family: s.name,
            entry: self.entry,
        }
    }
}

impl std::fmt::Display for Kernel {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}::{}", self.family, self.entry)
    }
}

/// `src` with its `//#include NAME` lines expanded.
fn expand(name: &str, src: &'static str) -> Cow<'static, str> {
    if !src.contains("//#include ") {
        return Cow::Borrowed(src);
    }
    let mut out = String::with_capacity(src.len() + 4096);
    for line in src.lines() {
        match line.trim().strip_prefix("//#include ") {
            Some(inc) => {
                let (_, text) = INCLUDES
                    .iter()
                    .find(|(n, _)| *n == inc.trim())
                    .unwrap_or_else(|| panic!("{name}: unknown include {inc:?}"));
                out.push_str(text);
            }
            None => out.push_str(line),
        }
        out.push('\n');
    }
    Cow::Owned(out)
}

/// Families compiled without wgpu's injected bounds checks and loop bounding: the NN kernels,
/// whose inner loops are a few loads and multiply-adds each, so the checks cost a large share,
/// and the splat, whose footprint loop is a few integer operations and a store per pixel (a
/// tenth of its instructions were the checks; docs/benchmarks.md). Its indices are clamped by construction: a footprint is clipped to its
/// band's columns and rows before any pixel is addressed, points are indexed below the chunk's
/// count, cameras below the group's band count (at most the uniform array's 512), hash slots
/// masked to the table (cover_delta reads the table from before an update only for points
/// covered before it, and the host binds one of the same size there); its loops run to the band
/// count and to a clipped footprint's area.
const UNCHECKED: &[&str] = &["conv", "conv_ocb8", "conv_ocb4", "peak", "splat"];

/// A family with some of its constant declarations replaced (a WGSL `const` that sizes
/// per-invocation arrays cannot be a pipeline `override`): same entry points, validated like
/// the families.
#[derive(Debug)]
pub struct Specialisation {
    pub name: &'static str,
    pub family: &'static str,
    /// (declaration in the family, the declaration that replaces it)
    pub swaps: &'static [(&'static str, &'static str)],
}

const CONV_OCB: &str = "const OCB: u32 = 16u;";

/// The convolutions with 8 output channels per invocation.
pub const CONV_OCB8: Specialisation = Specialisation {
    name: "conv_ocb8",
    family: "conv",
    swaps: &[(CONV_OCB, "const OCB: u32 = 8u;")],
};

/// The convolutions with 4 output channels per invocation.
pub const CONV_OCB4: Specialisation = Specialisation {
    name: "conv_ocb4",
    family: "conv",
    swaps: &[(CONV_OCB, "const OCB: u32 = 4u;")],
};

/// Every specialisation.
pub const VARIANTS: &[&Specialisation] = &[&CONV_OCB8, &CONV_OCB4];

/// Source of a kernel family or specialisation by name.
pub fn source(name: &str) -> Cow<'static, str> {
    if let Some((_, s)) = SHADERS.iter().find(|(n, _)| *n == name) {
        return expand(name, s);
    }
    let v = VARIANTS
        .iter()
        .find(|v| v.name == name)
        .unwrap_or_else(|| panic!("unknown kernel family {name}"));
    let (family, name) = (v.family, v.name);
    let mut text = source(family).into_owned();
    for (from, to) in v.swaps {
        assert!(
            text.contains(from),
            "{name}: {family} no longer declares {from:?}"
        );
        text = text.replace(from, to);
    }
    Cow::Owned(text)
}

/// Every family and specialisation with its source.
pub fn all_sources() -> Vec<(&'static str, Cow<'static, str>)> {
    SHADERS
        .iter()
        .map(|(n, _)| *n)
        .chain(VARIANTS.iter().map(|v| v.name))
        .map(|n| (n, source(n)))
        .collect()
}

/// Values of a family's pipeline-overridable constants (WGSL `override` declarations) by name:
/// a pipeline is specialised on them when it is built (naga folds them into the code the
/// driver compiles, so loops over them unroll and branches on them vanish).
pub type Constants<'a> = &'a [(&'static str, u32)];

/// A pipeline's cache key: its entry and the values of its constants.
type PipelineKey = (&'static str, &'static str, Vec<(&'static str, u32)>);

#[derive(Default)]
pub(crate) struct KernelCache {
    modules: Mutex<HashMap<&'static str, Arc<wgpu::ShaderModule>>>,
    pipelines: Mutex<HashMap<PipelineKey, Arc<wgpu::ComputePipeline>>>,
    bindings: Mutex<HashMap<Kernel, Arc<Vec<u32>>>>,
}

impl GpuContext {
    /// The compute pipeline of kernel `k` with its pipeline constants set to `constants`,
    /// built once per set of values.
    pub fn pipeline(&self, k: Kernel, constants: Constants) -> Arc<wgpu::ComputePipeline> {
        let (shader, entry) = (k.family, k.entry);
        let key = (shader, entry, constants.to_vec());
        if let Some(p) = self.kernels.pipelines.lock().unwrap().get(&key) {
            return p.clone();
        }
        let module = {
            let mut modules = self.kernels.modules.lock().unwrap();
            modules
                .entry(shader)
                .or_insert_with(|| {
                    let desc = wgpu::ShaderModuleDescriptor {
                        label: Some(shader),
                        source: wgpu::ShaderSource::Wgsl(source(shader)),
                    };
                    Arc::new(if UNCHECKED.contains(&shader) {
                        // SAFETY: these kernels clamp every index they compute to the tensor
                        // they address (tests compare them with the CPU references on edge
                        // shapes) and every loop has a bound from the uniform block.
                        unsafe {
                            self.device.create_shader_module_trusted(
                                desc,
                                wgpu::ShaderRuntimeChecks::unchecked(),
                            )
                        }
                    } else {
                        self.device.create_shader_module(desc)
                    })
                })
                .clone()
        };
        let values: Vec<(&str, f64)> = constants.iter().map(|&(n, v)| (n, v as f64)).collect();
        let pipeline = Arc::new(self.device.create_compute_pipeline(
            &wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &values,
                    ..Default::default()
                },
                cache: None,
            },
        ));
        self.kernels
            .pipelines
            .lock()
            .unwrap()
            .insert(key, pipeline.clone());
        pipeline
    }
}

impl GpuContext {
    /// The group-0 bindings that kernel `k` uses (its pipeline's layout holds exactly these),
    /// from naga's analysis of the source.
    pub fn bindings_used(&self, k: Kernel) -> Arc<Vec<u32>> {
        if let Some(b) = self.kernels.bindings.lock().unwrap().get(&k) {
            return b.clone();
        }
        let used = Arc::new(entry_bindings(&source(k.family), k.entry));
        self.kernels
            .bindings
            .lock()
            .unwrap()
            .insert(k, used.clone());
        used
    }
}

/// The compute entry points of a WGSL source, by naga (empty if it does not validate).
pub fn entry_points(src: &str) -> Vec<String> {
    analyse("entry points", src).map_or(Vec::new(), |(m, _)| {
        m.entry_points.iter().map(|e| e.name.clone()).collect()
    })
}

/// Bindings of group 0 used by entry point `entry` of a WGSL source (empty if it is unknown).
pub fn entry_bindings(src: &str, entry: &str) -> Vec<u32> {
    let Ok((module, info)) = analyse(entry, src) else {
        return Vec::new();
    };
    let Some(index) = module.entry_points.iter().position(|e| e.name == entry) else {
        return Vec::new();
    };
    let fi = info.get_entry_point(index);
    let mut out: Vec<u32> = module
        .global_variables
        .iter()
        .filter(|(h, _)| !fi[*h].is_empty())
        .filter_map(|(_, g)| {
            g.binding
                .as_ref()
                .filter(|b| b.group == 0)
                .map(|b| b.binding)
        })
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

/// naga capabilities the kernels are written against.
pub fn naga_capabilities() -> naga::valid::Capabilities {
    use naga::valid::Capabilities as C;
    C::SHADER_INT64 | C::SHADER_INT64_ATOMIC_MIN_MAX | C::SHADER_INT64_ATOMIC_ALL_OPS | C::FLOAT64
}

/// Parse and validate one WGSL source with naga; `Err` carries naga's report.
pub fn validate(name: &str, src: &str) -> Result<(), String> {
    analyse(name, src).map(|_| ())
}

/// The parsed module and naga's analysis of it.
fn analyse(name: &str, src: &str) -> Result<(naga::Module, naga::valid::ModuleInfo), String> {
    let module = naga::front::wgsl::parse_str(src).map_err(|e| e.emit_to_string(src))?;
    let info =
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga_capabilities())
            .validate(&module)
            .map_err(|e| format!("{name}: {}", e.emit_to_string(src)))?;
    Ok((module, info))
}
