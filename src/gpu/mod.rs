//! Headless GPU context: adapter choice, device features and limits, and the kernel cache.
//!
//! How it works: [`GpuContext::new`] enumerates adapters of the backends allowed by `WGPU_BACKEND`
//! (default: Vulkan), keeps those whose name contains `WGPU_ADAPTER_NAME` (case-insensitive) when
//! that is set, and prefers a discrete GPU, then integrated, virtual, CPU (lavapipe). It requests
//! the adapter's own limits (lavapipe: 128 MiB per storage binding) and the 64-bit atomic min/max
//! the splatting z-buffer needs. Most users take the process-wide [`GpuContext::shared`].
//! Kernels are WGSL files from `shaders/` embedded in the binary ([`kernels`]); their pipelines are
//! built once per context and reused. Buffers come from one pool ([`pool`], [`buffers`]) and
//! every kernel launch goes through one recorder ([`launch`]).

pub mod buffers;
pub mod kernels;
pub mod launch;
pub mod pool;

pub use launch::{at, groups, Bind, Buffered, Groups, WG};
pub use pool::{GpuBuffer, Usage};

use anyhow::{anyhow, bail, Result};
use std::sync::OnceLock;

/// Features every kernel may rely on.
pub const REQUIRED_FEATURES: wgpu::Features =
    wgpu::Features::SHADER_INT64.union(wgpu::Features::SHADER_INT64_ATOMIC_MIN_MAX);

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

    /// Create a new context (see the module docs for the adapter choice).
    pub fn new() -> Result<Self> {
        pollster::block_on(Self::new_async())
    }

    async fn new_async() -> Result<Self> {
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
        let features = REQUIRED_FEATURES;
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
        Ok(Self {
            device,
            queue,
            info,
            features,
            limits,
            kernels: kernels::KernelCache::default(),
            pool: Default::default(),
            recorder: Default::default(),
        })
    }

    /// Largest storage buffer binding in bytes (work above it is split).
    pub fn max_binding(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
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
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .map_err(|e| anyhow!("GPU wait failed: {e}"))?;
        Ok(())
    }

    /// Human-readable report for `cssc info`.
    pub fn describe(&self) -> String {
        let l = &self.limits;
        let mut s = String::new();
        s += &format!("adapter: {}\n", self.info.name);
        s += &format!("type: {:?}\n", self.info.device_type);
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

fn device_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}
