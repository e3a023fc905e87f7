//! Headless GPU context: adapter choice, device features and limits, and the kernel cache.
//!
//! How it works: [`GpuContext::new`] enumerates adapters of the backends allowed by `WGPU_BACKEND`
//! (default: Vulkan), keeps those whose name contains `WGPU_ADAPTER_NAME` (case-insensitive) when
//! that is set (else the NVIDIA adapter `CUDA_VISIBLE_DEVICES` names, see [`cuda_pick`], so a
//! Slurm task with one GPU uses that one), and prefers a discrete GPU, then integrated, virtual,
//! CPU (lavapipe). It requests
//! the adapter's own limits (lavapipe: 128 MiB per storage binding) and the 64-bit atomic min/max
//! the splatting z-buffer needs. Most users take the process-wide [`GpuContext::shared`].
//! Kernels are WGSL files from `shaders/` embedded in the binary ([`kernels`]); their pipelines are
//! built once per context and reused. Buffers come from one pool ([`pool`], [`buffers`]) and
//! every kernel launch goes through one recorder ([`launch`]).

pub mod bench;
pub mod buffers;
pub mod fault;
pub mod kernels;
pub mod launch;
pub mod pool;
pub mod timestamps;

pub use launch::{at, groups, plane_groups, profile_tag, Bind, Buffered, Groups, WG};
pub use pool::{GpuBuffer, Usage};

use anyhow::{anyhow, bail, Result};
use std::sync::OnceLock;

/// Features every kernel may rely on.
pub const REQUIRED_FEATURES: wgpu::Features =
    wgpu::Features::SHADER_INT64.union(wgpu::Features::SHADER_INT64_ATOMIC_MIN_MAX);

/// Features of the projection layer's backward pass (`shaders/project_backward.wgsl`: f64
/// prefix sums, 64-bit fixed-point atomic adds), requested where the adapter has them
/// (lavapipe and the desktop Vulkan drivers do); without them only that pass is refused.
pub const BACKWARD_FEATURES: wgpu::Features =
    wgpu::Features::SHADER_F64.union(wgpu::Features::SHADER_INT64_ATOMIC_ALL_OPS);

/// Sizes a context is held to below the adapter's own limits (see [`fault`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct Caps {
    /// Most bytes of buffers held at once (`CSSC_GPU_MEMORY`).
    pub memory: Option<u64>,
    /// Largest storage binding (`CSSC_MAX_BINDING`).
    pub binding: Option<u64>,
}

impl Caps {
    pub fn from_env() -> Result<Self> {
        Ok(Caps {
            memory: fault::env_bytes("CSSC_GPU_MEMORY")?,
            binding: fault::env_bytes("CSSC_MAX_BINDING")?,
        })
    }
}

/// A device and queue plus what was learnt about the adapter.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub features: wgpu::Features,
    pub limits: wgpu::Limits,
    pub(crate) kernels: kernels::KernelCache,
    /// Reused buffers (see [`pool`]).
    pub pool: std::sync::Arc<pool::BufferPool>,
    pub(crate) recorder: std::sync::Mutex<launch::Recorder>,
    /// The first error or loss the device reported ([`fault`]).
    pub faults: fault::Faults,
    /// `CSSC_GPU_MEMORY`: most bytes of buffers held at once.
    pub memory_budget: Option<u64>,
    /// `CSSC_MAX_BINDING`: a storage binding cap below the adapter's.
    binding_cap: Option<u64>,
    /// Under `CSSC_PROFILE` where the adapter has timestamp queries: each dispatch's device time.
    pub(crate) timestamps: Option<timestamps::Timestamps>,
}

static SHARED: OnceLock<std::result::Result<GpuContext, String>> = OnceLock::new();

impl GpuContext {
    /// The process-wide context, created on first use.
    pub fn shared() -> Result<&'static GpuContext> {
        SHARED
            .get_or_init(|| Self::new().map_err(|e| format!("{e:#}")))
            .as_ref()
            .map_err(|e| anyhow!("{e}"))
    }

    /// The fault the shared context's device reported, if it was created and one was: an error
    /// of a command after it is its consequence, so this is what the command should report.
    pub fn shared_fault() -> Option<String> {
        SHARED.get()?.as_ref().ok()?.faults.first()
    }

    /// Create a new context (see the module docs for the adapter choice), with the caps the
    /// environment sets ([`fault`]).
    pub fn new() -> Result<Self> {
        Self::with_caps(Caps::from_env()?)
    }

    /// Create a new context held to `caps`.
    pub fn with_caps(caps: Caps) -> Result<Self> {
        pollster::block_on(Self::new_async(caps))
    }

    async fn new_async(caps: Caps) -> Result<Self> {
        quiet_wayland_probe();
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::VULKAN;
        let desc = desc.with_env();
        let instance = wgpu::Instance::new(desc);
        let adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
        let wanted = std::env::var("WGPU_ADAPTER_NAME")
            .ok()
            .map(|s| s.to_lowercase());
        let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
        let mut candidates: Vec<wgpu::Adapter> = adapters
            .into_iter()
            .filter(|a| match &wanted {
                Some(w) => a.get_info().name.to_lowercase().contains(w),
                None => true,
            })
            .collect();
        if wanted.is_none() {
            let cuda = std::env::var("CUDA_VISIBLE_DEVICES").ok();
            let nvidia: Vec<String> = candidates
                .iter()
                .map(|a| a.get_info())
                .filter(|i| i.vendor == NVIDIA)
                .map(|i| i.device_pci_bus_id)
                .collect();
            let pick = cuda_pick(cuda.as_deref(), &nvidia)?;
            let mut k = 0;
            candidates.retain(|a| {
                let info = a.get_info();
                if info.vendor != NVIDIA {
                    return !matches!(pick, CudaPick::Index(_));
                }
                k += 1;
                match pick {
                    CudaPick::Any => true,
                    CudaPick::Hide => false,
                    CudaPick::Index(i) => i == k - 1,
                }
            });
        }
        if candidates.is_empty() {
            if let Some(w) = wanted {
                bail!(
                    "no GPU adapter matches WGPU_ADAPTER_NAME={w:?} (found: {})",
                    if names.is_empty() {
                        "none".to_string()
                    } else {
                        names.join(", ")
                    }
                );
            }
            bail!(
                "no Vulkan adapter found: install a Vulkan driver, e.g. `apt-get install -y mesa-vulkan-drivers libvulkan1` for lavapipe"
            );
        }
        candidates.sort_by_key(|a| device_rank(a.get_info().device_type));
        let adapter = candidates.swap_remove(0);
        let info = adapter.get_info();
        let have = adapter.features();
        if !have.contains(REQUIRED_FEATURES) {
            bail!(
                "adapter {:?} lacks required features {:?} (64-bit atomic min/max for splatting)",
                info.name,
                REQUIRED_FEATURES - have
            );
        }
        // Timestamp queries are only written while profiling (CSSC_PROFILE, or a
        // launch::device_ms_of scope); having the feature costs nothing otherwise.
        let timed = have.contains(wgpu::Features::TIMESTAMP_QUERY);
        let mut features = REQUIRED_FEATURES | (have & BACKWARD_FEATURES);
        if timed {
            features |= wgpu::Features::TIMESTAMP_QUERY;
        }
        let limits = adapter.limits();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("cssc"),
                required_features: features,
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| anyhow!("cannot open device on {:?}: {e}", info.name))?;
        let faults = fault::Faults::default();
        faults.install(&device, &info.name);
        let timestamps = timed.then(|| timestamps::Timestamps::new(&device, &queue));
        Ok(Self {
            device,
            queue,
            info,
            features,
            limits,
            kernels: kernels::KernelCache::default(),
            pool: Default::default(),
            recorder: Default::default(),
            faults,
            memory_budget: caps.memory,
            binding_cap: caps.binding,
            timestamps,
        })
    }

    /// Largest storage buffer binding in bytes (work above it is split).
    pub fn max_binding(&self) -> u64 {
        let adapter = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        self.binding_cap
            .map_or(adapter, |c| c.min(adapter) / 16 * 16)
    }

    /// Whether the adapter is a CPU implementation (lavapipe / llvmpipe).
    pub fn is_cpu(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// Submit what is recorded and block until all of it is done.
    pub fn wait(&self) -> Result<()> {
        self.flush();
        self.poll_wait()
    }

    /// Block until all submitted work is done.
    fn poll_wait(&self) -> Result<()> {
        let polled = self.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: None,
        });
        // a recorded fault explains a failed wait better than the wait's own error
        self.check()?;
        polled.map_err(|e| anyhow!("GPU wait failed: {e}"))?;
        Ok(())
    }

    /// Human-readable report for `cssc info`.
    pub fn describe(&self) -> String {
        let l = &self.limits;
        let mut s = String::new();
        s += &format!("adapter: {}\n", self.info.name);
        s += &format!("type: {:?}\n", self.info.device_type);
        if !self.info.device_pci_bus_id.is_empty() {
            s += &format!("pci bus: {}\n", self.info.device_pci_bus_id);
        }
        s += &format!("backend: {:?}\n", self.info.backend);
        s += &format!("driver: {} ({})\n", self.info.driver, self.info.driver_info);
        s += &format!("features in use: {:?}\n", self.features);
        s += "limits:\n";
        s += &format!(
            "  max_storage_buffer_binding_size: {} MiB\n",
            l.max_storage_buffer_binding_size >> 20
        );
        s += &format!("  max_buffer_size: {} MiB\n", l.max_buffer_size >> 20);
        s += &format!(
            "  max_storage_buffers_per_shader_stage: {}\n",
            l.max_storage_buffers_per_shader_stage
        );
        s += &format!(
            "  max_compute_workgroup_storage_size: {} B\n",
            l.max_compute_workgroup_storage_size
        );
        s += &format!(
            "  max_compute_invocations_per_workgroup: {}\n",
            l.max_compute_invocations_per_workgroup
        );
        s += &format!(
            "  max_compute_workgroup_size: {}x{}x{}\n",
            l.max_compute_workgroup_size_x,
            l.max_compute_workgroup_size_y,
            l.max_compute_workgroup_size_z
        );
        s += &format!(
            "  max_compute_workgroups_per_dimension: {}\n",
            l.max_compute_workgroups_per_dimension
        );
        s
    }

    /// Machine-readable report for `cssc info --json`.
    pub fn describe_json(&self) -> serde_json::Value {
        let l = &self.limits;
        serde_json::json!({
            "name": self.info.name,
            "device_type": format!("{:?}", self.info.device_type),
            "backend": format!("{:?}", self.info.backend),
            "driver": self.info.driver,
            "driver_info": self.info.driver_info,
            "features": format!("{:?}", self.features),
            "limits": {
                "max_storage_buffer_binding_size": l.max_storage_buffer_binding_size,
                "max_buffer_size": l.max_buffer_size,
                "max_storage_buffers_per_shader_stage": l.max_storage_buffers_per_shader_stage,
                "max_compute_workgroup_storage_size": l.max_compute_workgroup_storage_size,
                "max_compute_invocations_per_workgroup": l.max_compute_invocations_per_workgroup,
                "max_compute_workgroups_per_dimension": l.max_compute_workgroups_per_dimension,
            }
        })
    }
}

/// Mesa's Vulkan loader probes Wayland and prints "XDG_RUNTIME_DIR is invalid" on headless
/// machines; give it a private empty runtime dir when none is set, so stderr carries only our
/// own messages.
fn quiet_wayland_probe() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
            let user = std::env::var("USER").unwrap_or_else(|_| "user".into());
            let dir = std::env::temp_dir().join(format!("cssc-runtime-{user}"));
            if std::fs::create_dir_all(&dir).is_ok() {
                #[cfg(unix)]
                {
                    use std::os::unix::fs::PermissionsExt;
                    let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
                }
                std::env::set_var("XDG_RUNTIME_DIR", &dir);
            }
        }
    });
}

/// NVIDIA's PCI vendor id.
const NVIDIA: u32 = 0x10de;

/// What `CUDA_VISIBLE_DEVICES` says about the NVIDIA Vulkan adapters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CudaPick {
    /// No constraint (unset, no NVIDIA adapter, or entries that cannot be mapped: UUIDs).
    Any,
    /// An empty list or `-1`: no NVIDIA GPU may be used.
    Hide,
    /// The adapter at this index of the enumeration order (only that one).
    Index(usize),
}

/// The devices a `CUDA_VISIBLE_DEVICES` value lists (comma-separated, blanks dropped).
pub fn cuda_entries(var: &str) -> Vec<&str> {
    var.split(',')
        .map(str::trim)
        .filter(|e| !e.is_empty())
        .collect()
}

/// Map `CUDA_VISIBLE_DEVICES` onto the NVIDIA adapters, given by PCI bus id in enumeration
/// order. CUDA indices follow the PCI bus order (as Slurm's gres and `nvidia-smi` number them); the
/// first listed device is taken. When exactly as many NVIDIA adapters are visible as the list
/// names, the devices are fenced (Slurm's `ConstrainDevices`) and the first by bus is taken, since
/// the list then may hold the node's numbering.
pub fn cuda_pick(var: Option<&str>, buses: &[String]) -> Result<CudaPick> {
    let Some(var) = var else {
        return Ok(CudaPick::Any);
    };
    if buses.is_empty() {
        return Ok(CudaPick::Any);
    }
    let entries = cuda_entries(var);
    let Some(first) = entries.first() else {
        return Ok(CudaPick::Hide);
    };
    if first.starts_with('-') || *first == "NoDevFiles" {
        return Ok(CudaPick::Hide);
    }
    let Ok(want) = first.parse::<usize>() else {
        crate::warn(&format!("CUDA_VISIBLE_DEVICES={var:?} names devices by UUID, which cannot be matched to a Vulkan adapter; set WGPU_ADAPTER_NAME to choose one"));
        return Ok(CudaPick::Any);
    };
    let mut order: Vec<usize> = (0..buses.len()).collect();
    order.sort_by(|&a, &b| buses[a].cmp(&buses[b]).then(a.cmp(&b)));
    let rank = if entries.len() == buses.len() {
        0
    } else {
        want
    };
    match order.get(rank) {
        Some(&k) => Ok(CudaPick::Index(k)),
        None => bail!(
            "CUDA_VISIBLE_DEVICES={var:?} names GPU {want}, but only {} NVIDIA Vulkan adapter(s) are visible",
            buses.len()
        ),
    }
}

fn device_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

#[cfg(test)]
mod tests {
    use super::{cuda_pick, CudaPick};

    #[test]
    fn cuda_visible_devices_picks_one_nvidia_adapter() {
        let buses: Vec<String> = ["0000:41:00.0", "0000:01:00.0", "0000:81:00.0"]
            .map(String::from)
            .to_vec();
        assert_eq!(cuda_pick(None, &buses).unwrap(), CudaPick::Any);
        assert_eq!(cuda_pick(Some("0"), &[]).unwrap(), CudaPick::Any);
        // By PCI bus order: GPU 0 is bus 01 (enumerated second), GPU 2 is bus 81.
        assert_eq!(cuda_pick(Some("0"), &buses).unwrap(), CudaPick::Index(1));
        assert_eq!(cuda_pick(Some("2,1"), &buses).unwrap(), CudaPick::Index(2));
        // Fenced: as many adapters visible as listed, whatever the node numbering.
        assert_eq!(
            cuda_pick(Some("5,6,7"), &buses).unwrap(),
            CudaPick::Index(1)
        );
        assert_eq!(cuda_pick(Some(""), &buses).unwrap(), CudaPick::Hide);
        assert_eq!(cuda_pick(Some("-1"), &buses).unwrap(), CudaPick::Hide);
        assert_eq!(cuda_pick(Some("GPU-8a1b"), &buses).unwrap(), CudaPick::Any);
        let e = cuda_pick(Some("3"), &buses).unwrap_err();
        assert!(format!("{e}").contains("only 3 NVIDIA"), "{e}");
    }
}
