//! A small headless Vulkan compute context.
//!
//! Shaders reach every buffer through its device address
//! (`GL_EXT_buffer_reference`) and take one push-constant block, so there are
//! no descriptor sets: a kernel's pipeline layout is a single push-constant
//! range. Each transfer or run is one command buffer, submitted and waited for
//! with a timeout, so a stuck GPU is an error rather than a hang.
//!
//! Caller bugs (a write past a buffer's end, push constants of the wrong size,
//! a buffer or kernel of another context) panic, as slice indexing does;
//! everything Vulkan reports is a [`GpuError`].

use std::cell::{Cell, RefCell};
use std::ffi::{c_void, CStr};
use std::rc::Rc;
use std::sync::Mutex;

use ash::vk;

/// How to set up a [`Context`].
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Enables the Khronos validation layer; its warnings and errors are
    /// collected for [`Context::take_messages`].
    pub validation: bool,
}

impl Options {
    /// Validation as `LINESPACE_VK_VALIDATION` asks: `1` on, `0` off,
    /// anything else or unset `default` (off for users, on for the tests,
    /// which a GPU machine without the layer turns off).
    pub fn from_env(default: bool) -> Options {
        let v = std::env::var_os("LINESPACE_VK_VALIDATION");
        Options {
            validation: match v.as_ref().and_then(|v| v.to_str()) {
                Some("1") => true,
                Some("0") => false,
                _ => default,
            },
        }
    }
}

/// Why a GPU operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    #[error(
        "could not load the Vulkan loader (libvulkan): {0}; install a Vulkan driver \
         (e.g. Debian: mesa-vulkan-drivers)"
    )]
    NoLoader(String),
    #[error("no usable Vulkan device: {0}")]
    NoDevice(String),
    #[error(
        "validation was asked for but VK_LAYER_KHRONOS_validation is not installed \
         (Debian: vulkan-validationlayers)"
    )]
    NoValidationLayer,
    #[error("{what}: {code}")]
    Vk {
        what: &'static str,
        code: vk::Result,
    },
    #[error("the GPU device was lost")]
    DeviceLost,
    #[error("the GPU did not finish within {seconds} s")]
    Timeout { seconds: f64 },
    #[error("{what}: {bytes} bytes is beyond the device limit of {limit} bytes")]
    TooLarge {
        what: String,
        bytes: u64,
        limit: u64,
    },
}

/// Maps a failed Vulkan call to an error saying what was being done.
fn vk_err(what: &'static str) -> impl Fn(vk::Result) -> GpuError {
    move |code| match code {
        vk::Result::ERROR_DEVICE_LOST => GpuError::DeviceLost,
        code => GpuError::Vk { what, code },
    }
}

/// SPIR-V words from the bytes of a `.spv` file, whatever their alignment.
///
/// # Panics
/// If the length is not a whole number of 32-bit words.
pub fn spirv_words(bytes: &[u8]) -> Vec<u32> {
    assert_eq!(
        bytes.len() % 4,
        0,
        "SPIR-V is a whole number of 32-bit words"
    );
    bytes
        .chunks_exact(4)
        .map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]))
        .collect()
}

/// SPIR-V float-control execution modes and the capabilities that enable
/// them.
const DENORM_PRESERVE: (u32, u32) = (4459, 4464);
const SIGNED_ZERO_INF_NAN_PRESERVE: (u32, u32) = (4461, 4466);
const ROUNDING_MODE_RTE: (u32, u32) = (4462, 4467);

/// `spirv` with IEEE float semantics declared for its entry points: signed
/// zeros, infinities and NaNs preserved, and round-to-nearest-even, for 32-
/// and 64-bit floats (SPIR-V 1.4 float controls; the device must report the
/// matching properties, which [`Context::new`] requires). glslang 11 can
/// declare each mode for one width only, so the shaders are patched here.
///
/// # Panics
/// If `spirv` is not a SPIR-V module of version 1.4 or later.
pub fn with_float_controls(spirv: &[u32]) -> Vec<u32> {
    let modes: Vec<_> = [SIGNED_ZERO_INF_NAN_PRESERVE, ROUNDING_MODE_RTE]
        .into_iter()
        .flat_map(|m| [32, 64].map(|w| (m, w)))
        .collect();
    with_modes(spirv, &modes)
}

/// `spirv` with each `((mode, capability), width)` of `modes` declared for
/// every entry point where it is not yet, and each capability it lacks
/// declared once.
///
/// # Panics
/// If `spirv` is not a SPIR-V module of version 1.4 or later.
fn with_modes(spirv: &[u32], modes: &[((u32, u32), u32)]) -> Vec<u32> {
    assert!(
        spirv.len() >= 5 && spirv[0] == 0x0723_0203 && spirv[1] >= 0x0001_0400,
        "SPIR-V 1.4 or later"
    );
    let mut out = spirv[..5].to_vec();
    let (mut entries, mut modes_at, mut caps_at) = (Vec::new(), None, None);
    let (mut have, mut have_modes) = (Vec::new(), Vec::new());
    let mut at = 5;
    while at < spirv.len() {
        let (len, op) = ((spirv[at] >> 16) as usize, spirv[at] & 0xffff);
        assert!(len > 0 && at + len <= spirv.len(), "malformed SPIR-V");
        match op {
            17 => {
                // OpCapability
                caps_at = Some(out.len() + len);
                have.push(spirv[at + 1]);
            }
            15 => entries.push(spirv[at + 2]), // OpEntryPoint: its id
            16 => {
                // OpExecutionMode: entry, mode and (for float controls) width
                modes_at = Some(out.len() + len);
                if len == 4 {
                    have_modes.push([spirv[at + 1], spirv[at + 2], spirv[at + 3]]);
                }
            }
            _ => {}
        }
        out.extend_from_slice(&spirv[at..at + len]);
        at += len;
    }
    let modes_at = modes_at.expect("an OpExecutionMode (the workgroup size)");
    let declared: Vec<u32> = entries
        .iter()
        .flat_map(|&e| {
            modes
                .iter()
                .map(move |&((m, _), w)| [(4 << 16) | 16, e, m, w])
        })
        .filter(|d| !have_modes.contains(&[d[1], d[2], d[3]]))
        .flatten()
        .collect();
    out.splice(modes_at..modes_at, declared);
    let caps_at = caps_at.expect("an OpCapability");
    let mut caps: Vec<u32> = Vec::new();
    for &((_, c), _) in modes {
        if !have.contains(&c) && !caps.contains(&c) {
            caps.push(c);
        }
    }
    out.splice(
        caps_at..caps_at,
        caps.into_iter().flat_map(|c| [(2 << 16) | 17, c]),
    );
    out
}

/// The float controls a kernel gets on top of [`with_float_controls`]'s,
/// where the device offers them: denormals preserved (the CPU never
/// flushes them; without the mode a driver may), and round-to-nearest-even
/// for 16-bit floats where the device sets rounding modes of several widths
/// only together. Each is declared for a set of widths the device's
/// independence setting allows, or not at all.
fn device_modes(p: &vk::PhysicalDeviceVulkan12Properties) -> Vec<((u32, u32), u32)> {
    use vk::ShaderFloatControlsIndependence as Ind;
    // The widths to declare `mode` at, wanting 32 and 64, given which
    // widths support it ([16, 32, 64]) and how independently they are set.
    let widths = |ok: [vk::Bool32; 3], ind: Ind, have: &[u32]| -> Vec<u32> {
        let [w16, w32, w64] = ok.map(|b| b == vk::TRUE);
        let mut v = Vec::new();
        match ind {
            Ind::ALL => v.extend(
                [(w32, 32), (w64, 64)]
                    .into_iter()
                    .filter(|p| p.0)
                    .map(|p| p.1),
            ),
            // 16 and 64 bits together, 32 on its own.
            Ind::TYPE_32_ONLY => {
                if w32 {
                    v.push(32);
                }
                if w16 && w64 {
                    v.extend([16, 64]);
                }
            }
            _ if w16 && w32 && w64 => v.extend([16, 32, 64]),
            _ => {}
        }
        v.retain(|w| !have.contains(w));
        v
    };
    let denorm = widths(
        [
            p.shader_denorm_preserve_float16,
            p.shader_denorm_preserve_float32,
            p.shader_denorm_preserve_float64,
        ],
        p.denorm_behavior_independence,
        &[],
    );
    let rte = widths(
        [
            p.shader_rounding_mode_rte_float16,
            p.shader_rounding_mode_rte_float32,
            p.shader_rounding_mode_rte_float64,
        ],
        p.rounding_mode_independence,
        &[32, 64],
    );
    denorm
        .into_iter()
        .map(|w| (DENORM_PRESERVE, w))
        .chain(rte.into_iter().map(|w| (ROUNDING_MODE_RTE, w)))
        .collect()
}

/// One dispatch of a kernel: its push-constant bytes and workgroup counts.
#[derive(Debug, Clone)]
pub struct Dispatch {
    pub push: Vec<u8>,
    pub groups: [u32; 3],
}

/// The Vulkan instance, with the validation messenger when there is one.
struct Instance {
    /// Keeps libvulkan loaded for as long as any handle lives.
    _entry: ash::Entry,
    instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    /// The messenger's user data: boxed so its address never moves.
    messages: Box<Mutex<Vec<String>>>,
}

impl Drop for Instance {
    fn drop(&mut self) {
        // SAFETY: the device is gone (Shared drops it first); the messenger
        // goes before the instance it belongs to, and `messages` outlives both.
        unsafe {
            if let Some((loader, messenger)) = &self.debug {
                loader.destroy_debug_utils_messenger(*messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// A handle that must wait for the GPU before it is destroyed.
enum Dead {
    Buffer(vk::Buffer, vk::DeviceMemory, u64),
    Kernel(vk::Pipeline, vk::PipelineLayout),
}

/// What buffers and kernels need to free themselves, shared by reference
/// count so they may outlive their [`Context`].
struct Shared {
    device: ash::Device,
    /// Device memory held by live buffers.
    allocated: Cell<u64>,
    /// A submission timed out and may still use anything: handles dropped
    /// meanwhile wait in `graveyard` until it finishes.
    stalled: Cell<bool>,
    /// A submission never finished, even when waited for again at the end:
    /// every handle is left to the process's exit rather than waited for
    /// forever or freed while the GPU may use it.
    lost: Cell<bool>,
    graveyard: RefCell<Vec<Dead>>,
    /// Dropped by hand, after the device, unless `lost`.
    instance: std::mem::ManuallyDrop<Instance>,
}

impl Shared {
    /// Frees `dead` now, or once the stalled submission has finished.
    fn release(&self, dead: Dead) {
        if self.stalled.get() {
            self.graveyard.borrow_mut().push(dead);
        } else {
            self.destroy(dead);
        }
    }

    /// Frees what waited for a stalled submission, now finished.
    fn unstall(&self) {
        self.stalled.set(false);
        for dead in self.graveyard.take() {
            self.destroy(dead);
        }
    }

    fn destroy(&self, dead: Dead) {
        let d = &self.device;
        match dead {
            // SAFETY: no pending submission uses the handles (the context
            // is not stalled), and each is destroyed exactly once.
            Dead::Buffer(buffer, memory, held) => unsafe {
                d.destroy_buffer(buffer, None);
                d.free_memory(memory, None);
                self.allocated.set(self.allocated.get() - held);
            },
            // SAFETY: as above.
            Dead::Kernel(pipeline, layout) => unsafe {
                d.destroy_pipeline(pipeline, None);
                d.destroy_pipeline_layout(layout, None);
            },
        }
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        if self.lost.get() {
            return;
        }
        // SAFETY: every buffer, kernel and the context are gone; waiting
        // for idle (its error changes nothing here) makes the buried handles
        // and the device free to destroy.
        unsafe {
            let _ = self.device.device_wait_idle();
        }
        self.unstall();
        // SAFETY: all child objects of the device have been destroyed.
        unsafe { self.device.destroy_device(None) };
        // SAFETY: the device is gone and `instance` is not used again.
        unsafe { std::mem::ManuallyDrop::drop(&mut self.instance) };
    }
}

/// A device-local storage buffer with a device address.
pub struct Buffer {
    shared: Rc<Shared>,
    buffer: vk::Buffer,
    memory: vk::DeviceMemory,
    /// Bytes of device memory behind it (at least `size`).
    held: u64,
    size: u64,
    address: u64,
}

impl Buffer {
    /// Its device address, for shaders' `buffer_reference`s.
    pub fn address(&self) -> u64 {
        self.address
    }

    /// Its size in bytes, as asked for.
    pub fn size(&self) -> u64 {
        self.size
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        self.shared
            .release(Dead::Buffer(self.buffer, self.memory, self.held));
    }
}

/// A compute pipeline for one shader, with its push-constant size.
pub struct Kernel {
    shared: Rc<Shared>,
    pipeline: vk::Pipeline,
    layout: vk::PipelineLayout,
    push_bytes: u32,
}

impl Drop for Kernel {
    fn drop(&mut self) {
        self.shared
            .release(Dead::Kernel(self.pipeline, self.layout));
    }
}

/// Staging buffers move at most this much per submission, so large buffers
/// need no equally large host-visible allocation.
const STAGING_CHUNK: u64 = 64 << 20;

const DEFAULT_TIMEOUT_S: f64 = 120.0;

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// A Vulkan device with one compute queue, ready to move buffers and run
/// kernels.
pub struct Context {
    shared: Rc<Shared>,
    queue: vk::Queue,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    /// Two timestamps around each run.
    queries: vk::QueryPool,
    /// The last submission has not been waited for successfully yet.
    pending: Cell<bool>,
    timeout: f64,
    name: String,
    kind: &'static str,
    memory: vk::PhysicalDeviceMemoryProperties,
    max_groups: [u32; 3],
    max_bytes: u64,
    max_push: u32,
    timestamp_ns: f64,
    timestamp_mask: u64,
    /// [`device_modes`]: declared in every kernel.
    modes: Vec<((u32, u32), u32)>,
}

/// What device selection learns about one physical device.
struct Candidate {
    device: vk::PhysicalDevice,
    name: String,
    kind: vk::PhysicalDeviceType,
    queue_family: Option<(u32, u32)>,
    missing: Vec<String>,
}

fn kind_name(kind: vk::PhysicalDeviceType) -> &'static str {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual",
        vk::PhysicalDeviceType::CPU => "cpu",
        _ => "other",
    }
}

/// Lower is preferred: real GPUs before emulated ones.
fn kind_rank(kind: vk::PhysicalDeviceType) -> u32 {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

/// Collects validation warnings and errors into the context's message list.
unsafe extern "system" fn on_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: `user` is the boxed Mutex in `Instance`, alive until after the
    // messenger is destroyed; `data` is valid for this call.
    let (messages, text) = unsafe {
        let text = data
            .as_ref()
            .and_then(|d| d.message_as_c_str())
            .map_or_else(String::new, |m| m.to_string_lossy().into_owned());
        (&*(user as *const Mutex<Vec<String>>), text)
    };
    let mut list = messages.lock().unwrap_or_else(|e| e.into_inner());
    list.push(format!("{severity:?} {types:?}: {text}"));
    vk::FALSE
}

impl Context {
    /// Loads Vulkan, picks the best device with Vulkan 1.2, buffer device
    /// addresses, 64-bit floats and integers and timestamps (or the one whose
    /// name contains `LINESPACE_VK_DEVICE`), and opens it.
    pub fn new(opts: &Options) -> Result<Context, GpuError> {
        let instance = Self::instance(opts)?;
        let candidate = Self::choose(&instance.instance)?;
        let (family, timestamp_bits) = candidate
            .queue_family
            .ok_or_else(|| GpuError::NoDevice(format!("{}: no compute queue", candidate.name)))?;
        let inst = &instance.instance;
        let pd = candidate.device;

        // SAFETY: plain queries of a valid physical device.
        let (props, memory, extensions) = unsafe {
            (
                inst.get_physical_device_properties(pd),
                inst.get_physical_device_memory_properties(pd),
                inst.enumerate_device_extension_properties(pd),
            )
        };
        let extensions = extensions.map_err(vk_err("listing device extensions"))?;
        // maxBufferSize is a Vulkan 1.3 property, but a 1.2 instance may only
        // ask for it through VK_KHR_maintenance4.
        let has_maintenance4 = extensions
            .iter()
            .any(|e| e.extension_name_as_c_str() == Ok(vk::KHR_MAINTENANCE4_NAME));
        let mut p11 = vk::PhysicalDeviceVulkan11Properties::default();
        let mut p12 = vk::PhysicalDeviceVulkan12Properties::default();
        let mut p4 = vk::PhysicalDeviceMaintenance4Properties::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default()
            .push_next(&mut p11)
            .push_next(&mut p12);
        if has_maintenance4 {
            props2 = props2.push_next(&mut p4);
        }
        // SAFETY: the chain holds Vulkan 1.1 and 1.2 structures (the device
        // has Vulkan 1.2) and, where the device supports its extension, a
        // maintenance4 one.
        unsafe { inst.get_physical_device_properties2(pd, &mut props2) };
        let max_bytes = if has_maintenance4 {
            p11.max_memory_allocation_size.min(p4.max_buffer_size)
        } else {
            p11.max_memory_allocation_size
        };

        let priorities = [1.0];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family)
            .queue_priorities(&priorities)];
        let mut features12 =
            vk::PhysicalDeviceVulkan12Features::default().buffer_device_address(true);
        let mut features = vk::PhysicalDeviceFeatures2::default()
            .features(
                vk::PhysicalDeviceFeatures::default()
                    .shader_float64(true)
                    .shader_int64(true),
            )
            .push_next(&mut features12);
        let info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .push_next(&mut features);
        // SAFETY: `pd` comes from this instance; `info` and its chain live
        // through the call; the features were checked to be supported.
        let device = unsafe { inst.create_device(pd, &info, None) }
            .map_err(vk_err("creating the Vulkan device"))?;

        let limits = props.limits;

        let shared = Rc::new(Shared {
            device,
            allocated: Cell::new(0),
            stalled: Cell::new(false),
            lost: Cell::new(false),
            graveyard: RefCell::new(Vec::new()),
            instance: std::mem::ManuallyDrop::new(instance),
        });
        let d = &shared.device;
        // SAFETY: the family was created with one queue.
        let queue = unsafe { d.get_device_queue(family, 0) };
        // Null handles until created: Drop destroys whatever exists.
        let mut ctx = Context {
            shared: Rc::clone(&shared),
            queue,
            pool: vk::CommandPool::null(),
            cmd: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
            queries: vk::QueryPool::null(),
            pending: Cell::new(false),
            timeout: DEFAULT_TIMEOUT_S,
            name: candidate.name,
            kind: kind_name(candidate.kind),
            memory,
            max_groups: limits.max_compute_work_group_count,
            max_bytes,
            max_push: limits.max_push_constants_size,
            timestamp_ns: f64::from(limits.timestamp_period),
            timestamp_mask: if timestamp_bits >= 64 {
                u64::MAX
            } else {
                (1u64 << timestamp_bits) - 1
            },
            modes: device_modes(&p12),
        };
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(family)
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid device and create infos (here and below).
        ctx.pool = unsafe { d.create_command_pool(&pool_info, None) }
            .map_err(vk_err("creating a command pool"))?;
        let alloc = vk::CommandBufferAllocateInfo::default()
            .command_pool(ctx.pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: as above; freed with the pool.
        ctx.cmd = unsafe { d.allocate_command_buffers(&alloc) }
            .map_err(vk_err("allocating a command buffer"))?[0];
        // SAFETY: as above.
        ctx.fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }
            .map_err(vk_err("creating a fence"))?;
        let query_info = vk::QueryPoolCreateInfo::default()
            .query_type(vk::QueryType::TIMESTAMP)
            .query_count(2);
        // SAFETY: as above.
        ctx.queries = unsafe { d.create_query_pool(&query_info, None) }
            .map_err(vk_err("creating a timestamp query pool"))?;
        Ok(ctx)
    }

    /// The instance, with the validation layer and its messenger if asked.
    fn instance(opts: &Options) -> Result<Instance, GpuError> {
        // SAFETY: loading libvulkan runs its initialisers; that is the point.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| GpuError::NoLoader(e.to_string()))?;
        if opts.validation {
            // SAFETY: a plain query of the loader.
            let layers = unsafe { entry.enumerate_instance_layer_properties() }
                .map_err(vk_err("listing Vulkan layers"))?;
            if !layers
                .iter()
                .any(|l| l.layer_name_as_c_str() == Ok(VALIDATION_LAYER))
            {
                return Err(GpuError::NoValidationLayer);
            }
        }
        let messages = Box::new(Mutex::new(Vec::new()));
        let mut messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(
                vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                    | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
            )
            .message_type(
                vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                    | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                    | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
            )
            .pfn_user_callback(Some(on_message))
            .user_data(&*messages as *const Mutex<Vec<String>> as *mut c_void);
        let app = vk::ApplicationInfo::default()
            .application_name(c"linespace")
            .engine_name(c"linespace")
            .api_version(vk::API_VERSION_1_2);
        let layers = [VALIDATION_LAYER.as_ptr()];
        let extensions = [ash::ext::debug_utils::NAME.as_ptr()];
        let mut info = vk::InstanceCreateInfo::default().application_info(&app);
        if opts.validation {
            // Chained too, so instance creation and destruction are checked.
            info = info
                .enabled_layer_names(&layers)
                .enabled_extension_names(&extensions)
                .push_next(&mut messenger_info);
        }
        // SAFETY: `info` and everything it points to live through the call.
        let instance = unsafe { entry.create_instance(&info, None) }.map_err(|code| match code {
            vk::Result::ERROR_INCOMPATIBLE_DRIVER => GpuError::NoDevice(
                "no Vulkan driver found, or none supports Vulkan 1.2 (install one, e.g. Debian: mesa-vulkan-drivers)"
                    .into(),
            ),
            code => vk_err("creating the Vulkan instance")(code),
        })?;
        let mut instance = Instance {
            _entry: entry,
            instance,
            debug: None,
            messages,
        };
        if opts.validation {
            let loader = ash::ext::debug_utils::Instance::new(&instance._entry, &instance.instance);
            // SAFETY: the extension is enabled; the user data outlives the
            // messenger (see `Instance`).
            let messenger = unsafe { loader.create_debug_utils_messenger(&messenger_info, None) }
                .map_err(vk_err("creating the validation messenger"))?;
            instance.debug = Some((loader, messenger));
        }
        Ok(instance)
    }

    /// The physical device to use, or why there is none.
    fn choose(instance: &ash::Instance) -> Result<Candidate, GpuError> {
        // SAFETY: a plain query of a valid instance.
        let devices = unsafe { instance.enumerate_physical_devices() }
            .map_err(vk_err("listing Vulkan devices"))?;
        let mut candidates: Vec<Candidate> = devices
            .into_iter()
            .map(|pd| Self::examine(instance, pd))
            .collect();
        if candidates.is_empty() {
            return Err(GpuError::NoDevice("no Vulkan devices found".into()));
        }
        let describe = |cs: &[Candidate]| {
            cs.iter()
                .map(|c| {
                    let lacks = if c.missing.is_empty() {
                        String::from("usable")
                    } else {
                        format!("lacks {}", c.missing.join(", "))
                    };
                    format!("{} ({}): {lacks}", c.name, kind_name(c.kind))
                })
                .collect::<Vec<_>>()
                .join("; ")
        };
        if let Ok(wanted) = std::env::var("LINESPACE_VK_DEVICE") {
            let needle = wanted.to_lowercase();
            let (named, others): (Vec<_>, Vec<_>) = candidates
                .into_iter()
                .partition(|c| c.name.to_lowercase().contains(&needle));
            if named.is_empty() {
                return Err(GpuError::NoDevice(format!(
                    "LINESPACE_VK_DEVICE={wanted} names none of: {}",
                    describe(&others)
                )));
            }
            candidates = named;
        }
        let summary = describe(&candidates);
        candidates
            .into_iter()
            .filter(|c| c.missing.is_empty())
            .min_by_key(|c| kind_rank(c.kind))
            .ok_or(GpuError::NoDevice(summary))
    }

    /// What `pd` offers of what the context needs.
    fn examine(instance: &ash::Instance, pd: vk::PhysicalDevice) -> Candidate {
        // SAFETY: plain queries of a physical device of this instance.
        let (props, families) = unsafe {
            (
                instance.get_physical_device_properties(pd),
                instance.get_physical_device_queue_family_properties(pd),
            )
        };
        let name = props.device_name_as_c_str().map_or_else(
            |_| String::from("(unnamed)"),
            |n| n.to_string_lossy().into_owned(),
        );
        let mut missing = Vec::new();
        let compute: Vec<(u32, u32)> = (0u32..)
            .zip(&families)
            .filter(|(_, f)| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .map(|(i, f)| (i, f.timestamp_valid_bits))
            .collect();
        let queue_family = compute.iter().copied().find(|&(_, bits)| bits > 0);
        if compute.is_empty() {
            missing.push("a compute queue".into());
        } else if queue_family.is_none() {
            missing.push("timestamps on a compute queue".into());
        }
        if props.api_version < vk::API_VERSION_1_2 {
            missing.push(format!(
                "Vulkan 1.2 (has {}.{})",
                vk::api_version_major(props.api_version),
                vk::api_version_minor(props.api_version)
            ));
        } else {
            let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
            let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f12);
            // SAFETY: the chain holds a Vulkan 1.2 structure and the device
            // has Vulkan 1.2.
            unsafe { instance.get_physical_device_features2(pd, &mut f2) };
            let core = f2.features;
            if core.shader_float64 == vk::FALSE {
                missing.push("shaderFloat64".into());
            }
            if core.shader_int64 == vk::FALSE {
                missing.push("shaderInt64".into());
            }
            if f12.buffer_device_address == vk::FALSE {
                missing.push("bufferDeviceAddress".into());
            }
            // The float controls that `with_float_controls` declares.
            let mut p12 = vk::PhysicalDeviceVulkan12Properties::default();
            let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut p12);
            // SAFETY: as above.
            unsafe { instance.get_physical_device_properties2(pd, &mut p2) };
            for (ok, what) in [
                (
                    p12.shader_signed_zero_inf_nan_preserve_float32,
                    "shaderSignedZeroInfNanPreserveFloat32",
                ),
                (
                    p12.shader_signed_zero_inf_nan_preserve_float64,
                    "shaderSignedZeroInfNanPreserveFloat64",
                ),
                (
                    p12.shader_rounding_mode_rte_float32,
                    "shaderRoundingModeRTEFloat32",
                ),
                (
                    p12.shader_rounding_mode_rte_float64,
                    "shaderRoundingModeRTEFloat64",
                ),
            ] {
                if ok == vk::FALSE {
                    missing.push(what.into());
                }
            }
        }
        Candidate {
            device: pd,
            name,
            kind: props.device_type,
            queue_family,
            missing,
        }
    }

    pub fn device_name(&self) -> &str {
        &self.name
    }

    /// "discrete", "integrated", "virtual", "cpu" or "other".
    pub fn device_type(&self) -> &'static str {
        self.kind
    }

    /// The most workgroups one dispatch may have along each axis.
    pub fn max_workgroups(&self) -> [u32; 3] {
        self.max_groups
    }

    /// Whether kernels keep 32- and 64-bit denormals, as the CPU does (the
    /// kernels ask for it where the device offers it); where not, a driver
    /// may flush them to zero.
    pub fn preserves_denormals(&self) -> bool {
        [32, 64]
            .iter()
            .all(|w| self.modes.contains(&(DENORM_PRESERVE, *w)))
    }

    /// The largest buffer this device can allocate in one piece.
    pub fn max_buffer_bytes(&self) -> u64 {
        self.max_bytes
    }

    /// A device-local storage buffer with a device address, filled with
    /// `bytes` through a staging buffer (zero length: a 16-byte buffer).
    pub fn upload(&self, what: &str, bytes: &[u8]) -> Result<Buffer, GpuError> {
        let len = bytes.len() as u64;
        let buf = self.device_buffer(what, len)?;
        if len < buf.size {
            self.zero(&buf)?;
        }
        self.write(&buf, 0, bytes)?;
        Ok(buf)
    }

    /// A zero-filled device-local storage buffer of `bytes` bytes (at least
    /// 16).
    pub fn storage(&self, what: &str, bytes: u64) -> Result<Buffer, GpuError> {
        let buf = self.device_buffer(what, bytes)?;
        self.zero(&buf)?;
        Ok(buf)
    }

    /// Overwrites `buf[offset..offset + bytes.len()]` through a staging
    /// buffer (per-frame updates).
    ///
    /// # Panics
    /// If the range is not inside the buffer, or the buffer belongs to
    /// another context.
    pub fn write(&self, buf: &Buffer, offset: u64, bytes: &[u8]) -> Result<(), GpuError> {
        self.check_own(&buf.shared);
        let end = offset.checked_add(bytes.len() as u64);
        assert!(
            end.is_some_and(|end| end <= buf.size),
            "write of {} bytes at offset {offset} into a buffer of {} bytes",
            bytes.len(),
            buf.size
        );
        if bytes.is_empty() {
            return Ok(());
        }
        let chunk = (bytes.len() as u64).min(STAGING_CHUNK);
        let (staging, mapped) = self.staging("a staging buffer for a write", chunk, false)?;
        let mut at = offset;
        for part in bytes.chunks(chunk as usize) {
            // SAFETY: the mapping holds `chunk` >= part.len() bytes and the
            // GPU is done with it (each submission is waited for).
            unsafe { std::ptr::copy_nonoverlapping(part.as_ptr(), mapped, part.len()) };
            let region = vk::BufferCopy {
                src_offset: 0,
                dst_offset: at,
                size: part.len() as u64,
            };
            self.submit(|d, cmd| {
                // SAFETY: both buffers are alive, the region lies inside both.
                unsafe { d.cmd_copy_buffer(cmd, staging.buffer, buf.buffer, &[region]) }
            })?;
            at += part.len() as u64;
        }
        Ok(())
    }

    /// Reads the whole buffer back.
    ///
    /// # Panics
    /// If the buffer belongs to another context.
    pub fn read(&self, buf: &Buffer) -> Result<Vec<u8>, GpuError> {
        self.check_own(&buf.shared);
        let chunk = buf.size.min(STAGING_CHUNK);
        let (staging, mapped) = self.staging("a staging buffer for a read", chunk, true)?;
        let mut out = Vec::with_capacity(buf.size as usize);
        let mut at = 0;
        while at < buf.size {
            let len = (buf.size - at).min(chunk);
            let region = vk::BufferCopy {
                src_offset: at,
                dst_offset: 0,
                size: len,
            };
            self.submit(|d, cmd| {
                let to_host = [vk::MemoryBarrier::default()
                    .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                    .dst_access_mask(vk::AccessFlags::HOST_READ)];
                // SAFETY: both buffers are alive, the region lies inside
                // both; the barrier makes the copy visible to the host.
                unsafe {
                    d.cmd_copy_buffer(cmd, buf.buffer, staging.buffer, &[region]);
                    d.cmd_pipeline_barrier(
                        cmd,
                        vk::PipelineStageFlags::TRANSFER,
                        vk::PipelineStageFlags::HOST,
                        vk::DependencyFlags::empty(),
                        &to_host,
                        &[],
                        &[],
                    );
                }
            })?;
            // SAFETY: the copy has finished and made `len` <= `chunk` bytes
            // visible in the mapping.
            out.extend_from_slice(unsafe { std::slice::from_raw_parts(mapped, len as usize) });
            at += len;
        }
        Ok(out)
    }

    /// A compute pipeline for `spirv` (entry point "main") whose push
    /// constants are `push_bytes` long.
    ///
    /// # Panics
    /// If `spirv` does not start with the SPIR-V magic number, or
    /// `push_bytes` is not a multiple of 4 within the device's limit.
    pub fn kernel(&self, spirv: &[u32], push_bytes: u32) -> Result<Kernel, GpuError> {
        assert_eq!(spirv.first(), Some(&0x0723_0203), "not SPIR-V");
        assert!(
            push_bytes.is_multiple_of(4) && push_bytes <= self.max_push,
            "push constants of {push_bytes} bytes (a multiple of 4, at most {})",
            self.max_push
        );
        let d = &self.shared.device;
        // Float controls need SPIR-V 1.4.
        let patched = (!self.modes.is_empty() && spirv.get(1) >= Some(&0x0001_0400))
            .then(|| with_modes(spirv, &self.modes));
        let code = patched.as_deref().unwrap_or(spirv);
        // SAFETY: valid device; `code` outlives the call.
        let module = unsafe {
            d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(code), None)
        }
        .map_err(vk_err("creating a shader module"))?;
        let ranges = [vk::PushConstantRange {
            stage_flags: vk::ShaderStageFlags::COMPUTE,
            offset: 0,
            size: push_bytes,
        }];
        let ranges: &[_] = if push_bytes == 0 { &[] } else { &ranges };
        // Null pipeline until created: Drop destroys whatever exists.
        let mut kernel = Kernel {
            shared: Rc::clone(&self.shared),
            pipeline: vk::Pipeline::null(),
            layout: vk::PipelineLayout::null(),
            push_bytes,
        };
        let layout_info = vk::PipelineLayoutCreateInfo::default().push_constant_ranges(ranges);
        // SAFETY: valid device and create info.
        let layout = unsafe { d.create_pipeline_layout(&layout_info, None) };
        let pipeline = layout.map(|layout| {
            kernel.layout = layout;
            let stage = vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::COMPUTE)
                .module(module)
                .name(c"main");
            let info = vk::ComputePipelineCreateInfo::default()
                .stage(stage)
                .layout(layout);
            // SAFETY: module and layout are alive; one create info, so one
            // pipeline (null on failure).
            unsafe { d.create_compute_pipelines(vk::PipelineCache::null(), &[info], None) }
        });
        // SAFETY: the pipeline (if any) no longer needs its module.
        unsafe { d.destroy_shader_module(module, None) };
        let pipelines = pipeline
            .map_err(vk_err("creating a pipeline layout"))?
            .map_err(|(_, code)| vk_err("creating a compute pipeline")(code))?;
        kernel.pipeline = pipelines[0];
        Ok(kernel)
    }

    /// Records all dispatches into one command buffer (a compute→compute
    /// memory barrier between consecutive dispatches, a timestamp before the
    /// first and after the last), submits, waits with the timeout, and
    /// returns the GPU seconds between the timestamps (0 for no dispatches).
    ///
    /// # Panics
    /// If a dispatch's push constants are not the kernel's size, its
    /// workgroups exceed [`Context::max_workgroups`], or the kernel belongs
    /// to another context.
    pub fn run(&self, kernel: &Kernel, dispatches: &[Dispatch]) -> Result<f64, GpuError> {
        self.check_own(&kernel.shared);
        for dispatch in dispatches {
            assert_eq!(
                dispatch.push.len(),
                kernel.push_bytes as usize,
                "push constants of a dispatch"
            );
            assert!(
                dispatch
                    .groups
                    .iter()
                    .zip(&self.max_groups)
                    .all(|(g, m)| g <= m),
                "dispatch of {:?} workgroups exceeds the device's {:?}",
                dispatch.groups,
                self.max_groups
            );
        }
        if dispatches.is_empty() {
            return Ok(0.0);
        }
        self.submit(|d, cmd| {
            let between = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::SHADER_WRITE)
                .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE)];
            // SAFETY: the pipeline, layout and query pool are alive; push
            // constants match the layout's range (checked above).
            unsafe {
                d.cmd_reset_query_pool(cmd, self.queries, 0, 2);
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, kernel.pipeline);
                d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::TOP_OF_PIPE, self.queries, 0);
                for (i, dispatch) in dispatches.iter().enumerate() {
                    if i > 0 {
                        d.cmd_pipeline_barrier(
                            cmd,
                            vk::PipelineStageFlags::COMPUTE_SHADER,
                            vk::PipelineStageFlags::COMPUTE_SHADER,
                            vk::DependencyFlags::empty(),
                            &between,
                            &[],
                            &[],
                        );
                    }
                    if !dispatch.push.is_empty() {
                        d.cmd_push_constants(
                            cmd,
                            kernel.layout,
                            vk::ShaderStageFlags::COMPUTE,
                            0,
                            &dispatch.push,
                        );
                    }
                    let [x, y, z] = dispatch.groups;
                    d.cmd_dispatch(cmd, x, y, z);
                }
                d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, self.queries, 1);
            }
        })?;
        let mut stamps = [0u64; 2];
        // SAFETY: both queries were written by the finished submission.
        unsafe {
            self.shared.device.get_query_pool_results(
                self.queries,
                0,
                &mut stamps,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .map_err(vk_err("reading GPU timestamps"))?;
        let ticks = stamps[1].wrapping_sub(stamps[0]) & self.timestamp_mask;
        Ok(ticks as f64 * self.timestamp_ns * 1e-9)
    }

    /// How long a submission may take before it is reported as
    /// [`GpuError::Timeout`] (default 120 s). The next call first waits for
    /// the timed-out submission again, so a slow GPU can catch up.
    pub fn set_timeout(&mut self, seconds: f64) {
        self.timeout = seconds;
    }

    /// Validation messages (warning and error severity, all message types)
    /// collected since the last call; empty when validation is off.
    pub fn take_messages(&self) -> Vec<String> {
        let messages = &self.shared.instance.messages;
        std::mem::take(&mut *messages.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Bytes of device memory this context currently holds in buffers.
    pub fn allocated_bytes(&self) -> u64 {
        self.shared.allocated.get()
    }

    fn check_own(&self, shared: &Rc<Shared>) {
        assert!(
            Rc::ptr_eq(shared, &self.shared),
            "a buffer or kernel of another GPU context"
        );
    }

    /// A storage buffer in device-local memory, not yet filled.
    fn device_buffer(&self, what: &str, bytes: u64) -> Result<Buffer, GpuError> {
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER
            | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS
            | vk::BufferUsageFlags::TRANSFER_SRC
            | vk::BufferUsageFlags::TRANSFER_DST;
        self.buffer(
            what,
            bytes.max(16),
            usage,
            vk::MemoryPropertyFlags::DEVICE_LOCAL,
            vk::MemoryPropertyFlags::empty(),
        )
    }

    /// A mapped host-visible buffer; reads prefer cached memory, which is
    /// far faster for the CPU to read on discrete GPUs.
    fn staging(&self, what: &str, bytes: u64, read: bool) -> Result<(Buffer, *mut u8), GpuError> {
        let (usage, prefer) = if read {
            (
                vk::BufferUsageFlags::TRANSFER_DST,
                vk::MemoryPropertyFlags::HOST_CACHED,
            )
        } else {
            (
                vk::BufferUsageFlags::TRANSFER_SRC,
                vk::MemoryPropertyFlags::empty(),
            )
        };
        let need = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let buf = self.buffer(what, bytes, usage, need, prefer)?;
        // SAFETY: host-visible memory, not mapped yet; it stays mapped
        // until freed, which unmaps it.
        let mapped = unsafe {
            self.shared.device.map_memory(
                buf.memory,
                0,
                vk::WHOLE_SIZE,
                vk::MemoryMapFlags::empty(),
            )
        }
        .map_err(vk_err("mapping a staging buffer"))?;
        Ok((buf, mapped.cast()))
    }

    /// A buffer of `bytes` bytes bound to its own allocation of a memory type
    /// with `need` (and `prefer`, where there is one).
    fn buffer(
        &self,
        what: &str,
        bytes: u64,
        usage: vk::BufferUsageFlags,
        need: vk::MemoryPropertyFlags,
        prefer: vk::MemoryPropertyFlags,
    ) -> Result<Buffer, GpuError> {
        // Zero fills cover whole words only.
        let padded = bytes.next_multiple_of(4);
        if padded > self.max_bytes {
            return Err(GpuError::TooLarge {
                what: what.to_owned(),
                bytes,
                limit: self.max_bytes,
            });
        }
        let d = &self.shared.device;
        let info = vk::BufferCreateInfo::default()
            .size(padded)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid device and create info.
        let buffer =
            unsafe { d.create_buffer(&info, None) }.map_err(vk_err("creating a buffer"))?;
        // Null memory until allocated: Drop frees whatever exists.
        let mut buf = Buffer {
            shared: Rc::clone(&self.shared),
            buffer,
            memory: vk::DeviceMemory::null(),
            held: 0,
            size: bytes,
            address: 0,
        };
        // SAFETY: `buffer` is alive.
        let reqs = unsafe { d.get_buffer_memory_requirements(buffer) };
        let type_index = self
            .memory_type(reqs.memory_type_bits, need | prefer)
            .or_else(|| self.memory_type(reqs.memory_type_bits, need))
            .ok_or(GpuError::Vk {
                what: "finding a memory type for a buffer",
                code: vk::Result::ERROR_OUT_OF_DEVICE_MEMORY,
            })?;
        let address = usage.contains(vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS);
        let mut flags =
            vk::MemoryAllocateFlagsInfo::default().flags(vk::MemoryAllocateFlags::DEVICE_ADDRESS);
        let mut alloc = vk::MemoryAllocateInfo::default()
            .allocation_size(reqs.size)
            .memory_type_index(type_index);
        if address {
            alloc = alloc.push_next(&mut flags);
        }
        let alloc_what = if address {
            "allocating device memory for a storage buffer"
        } else {
            "allocating host memory for a staging buffer"
        };
        // SAFETY: valid device and allocate info.
        buf.memory = unsafe { d.allocate_memory(&alloc, None) }.map_err(vk_err(alloc_what))?;
        buf.held = reqs.size;
        self.shared
            .allocated
            .set(self.shared.allocated.get() + reqs.size);
        // SAFETY: fresh buffer and memory of a type it allows, offset 0.
        unsafe { d.bind_buffer_memory(buffer, buf.memory, 0) }
            .map_err(vk_err("binding buffer memory"))?;
        if address {
            // SAFETY: the buffer has SHADER_DEVICE_ADDRESS usage and memory
            // allocated with DEVICE_ADDRESS, bound above.
            buf.address = unsafe {
                d.get_buffer_device_address(&vk::BufferDeviceAddressInfo::default().buffer(buffer))
            };
        }
        Ok(buf)
    }

    /// The first memory type allowed by `bits` that has all of `flags`.
    fn memory_type(&self, bits: u32, flags: vk::MemoryPropertyFlags) -> Option<u32> {
        let count = self.memory.memory_type_count as usize;
        (0u32..)
            .zip(&self.memory.memory_types[..count])
            .find(|&(i, t)| bits & (1 << i) != 0 && t.property_flags.contains(flags))
            .map(|(i, _)| i)
    }

    /// Fills the whole buffer with zeros.
    fn zero(&self, buf: &Buffer) -> Result<(), GpuError> {
        self.submit(|d, cmd| {
            // SAFETY: the buffer is alive and its size a multiple of 4.
            unsafe { d.cmd_fill_buffer(cmd, buf.buffer, 0, vk::WHOLE_SIZE, 0) }
        })
    }

    /// Records `record` after a barrier that orders it behind all earlier
    /// work, submits it, and waits for it.
    fn submit(&self, record: impl FnOnce(&ash::Device, vk::CommandBuffer)) -> Result<(), GpuError> {
        self.settle()?;
        let d = &self.shared.device;
        let cmd = self.cmd;
        let after_all = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::MEMORY_WRITE)
            .dst_access_mask(vk::AccessFlags::MEMORY_READ | vk::AccessFlags::MEMORY_WRITE)];
        let begin = vk::CommandBufferBeginInfo::default()
            .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
        // SAFETY: the fence and command buffer are not in use (settled
        // above) and belong to this device.
        unsafe {
            d.reset_fences(&[self.fence])
                .map_err(vk_err("resetting a fence"))?;
            d.reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())
                .map_err(vk_err("resetting the command buffer"))?;
            d.begin_command_buffer(cmd, &begin)
                .map_err(vk_err("beginning a command buffer"))?;
            d.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::DependencyFlags::empty(),
                &after_all,
                &[],
                &[],
            );
        }
        record(d, cmd);
        let cmds = [cmd];
        let submits = [vk::SubmitInfo::default().command_buffers(&cmds)];
        // SAFETY: the command buffer is recorded; queue and fence are this
        // device's and the fence is unsignalled.
        unsafe {
            d.end_command_buffer(cmd)
                .map_err(vk_err("recording a command buffer"))?;
            d.queue_submit(self.queue, &submits, self.fence)
                .map_err(vk_err("submitting to the GPU"))?;
        }
        self.pending.set(true);
        self.settle()
    }

    /// Waits for the last submission, if it has not finished yet.
    fn settle(&self) -> Result<(), GpuError> {
        if !self.pending.get() {
            return Ok(());
        }
        // Saturating: NaN and negative timeouts wait not at all.
        let nanos = (self.timeout * 1e9) as u64;
        // SAFETY: the fence belongs to this device.
        match unsafe {
            self.shared
                .device
                .wait_for_fences(&[self.fence], true, nanos)
        } {
            Ok(()) => {
                self.pending.set(false);
                self.shared.unstall();
                Ok(())
            }
            Err(vk::Result::TIMEOUT) => {
                self.shared.stalled.set(true);
                Err(GpuError::Timeout {
                    seconds: self.timeout,
                })
            }
            Err(code) => Err(vk_err("waiting for the GPU")(code)),
        }
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        let d = &self.shared.device;
        if self.pending.get() {
            let nanos = (self.timeout * 1e9) as u64;
            // SAFETY: the fence belongs to this device.
            if unsafe { d.wait_for_fences(&[self.fence], true, nanos) }.is_err() {
                self.shared.lost.set(true);
                return;
            }
            self.pending.set(false);
        }
        // SAFETY: after waiting for idle (an error changes nothing here)
        // nothing uses these handles; null ones are ignored by Vulkan.
        unsafe {
            let _ = d.device_wait_idle();
            d.destroy_query_pool(self.queries, None);
            d.destroy_fence(self.fence, None);
            d.destroy_command_pool(self.pool, None);
        }
        self.shared.unstall();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether the tests validate: unless `LINESPACE_VK_VALIDATION=0`, as
    /// in `tests/gpu.rs` (for GPUs whose machine lacks the layer).
    fn validating() -> bool {
        Options::from_env(true).validation
    }

    /// A context, validating as [`validating`] says, or `None` (test
    /// skipped) where Vulkan is missing; on CI a missing Vulkan fails
    /// instead.
    fn context() -> Option<Context> {
        match Context::new(&Options {
            validation: validating(),
        }) {
            Ok(ctx) => Some(ctx),
            Err(
                e @ (GpuError::NoLoader(_) | GpuError::NoDevice(_) | GpuError::NoValidationLayer),
            ) => {
                assert!(
                    std::env::var("CI").as_deref() != Ok("true"),
                    "Vulkan is required on CI: {e}"
                );
                crate::test_skipped(&e.to_string());
                None
            }
            Err(e) => panic!("creating the GPU context: {e}"),
        }
    }

    /// [`context`] for tests of validation itself: `None` (skipped) where
    /// validation is off.
    fn validating_context() -> Option<Context> {
        if !validating() {
            crate::test_skipped("validation tests: LINESPACE_VK_VALIDATION=0 turns validation off");
            return None;
        }
        context()
    }

    fn assert_quiet(ctx: &Context) {
        let messages = ctx.take_messages();
        assert!(
            messages.is_empty(),
            "validation messages:\n{}",
            messages.join("\n")
        );
    }

    fn selftest(ctx: &Context) -> Kernel {
        let spirv = spirv_words(include_bytes!("../../shaders/selftest.spv"));
        ctx.kernel(&spirv, 24).expect("self-test kernel")
    }

    /// Push constants of the self-test shader.
    fn push(src: &Buffer, dst: &Buffer, base: u32, count: u32) -> Vec<u8> {
        let mut p = Vec::with_capacity(24);
        p.extend_from_slice(&src.address().to_le_bytes());
        p.extend_from_slice(&dst.address().to_le_bytes());
        p.extend_from_slice(&base.to_le_bytes());
        p.extend_from_slice(&count.to_le_bytes());
        p
    }

    fn words(bytes: &[u8]) -> Vec<u32> {
        bytes
            .chunks_exact(4)
            .map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]))
            .collect()
    }

    #[test]
    fn selftest_shader_runs() {
        let Some(ctx) = context() else { return };
        println!("device: {} ({})", ctx.device_name(), ctx.device_type());
        let input: Vec<u32> = (0..1000u32).map(|i| i * 7 + 3).collect();
        let bytes: Vec<u8> = input.iter().flat_map(|x| x.to_le_bytes()).collect();
        let src = ctx.upload("self-test input", &bytes).unwrap();
        let dst = ctx.storage("self-test output", bytes.len() as u64).unwrap();
        assert_eq!(src.size(), bytes.len() as u64);
        assert_ne!(src.address(), 0);
        assert!(ctx.allocated_bytes() >= 2 * bytes.len() as u64);
        let kernel = selftest(&ctx);
        let n = input.len() as u32;

        let one = [Dispatch {
            push: push(&src, &dst, 0, n),
            groups: [n.div_ceil(64), 1, 1],
        }];
        let seconds = ctx.run(&kernel, &one).unwrap();
        assert!(seconds.is_finite() && seconds >= 0.0, "{seconds} s");
        let want: Vec<u32> = input.iter().map(|x| 2 * x + 1).collect();
        assert_eq!(words(&ctx.read(&dst).unwrap()), want);

        // Four dispatches of 5 groups (320 items) each, offset by `base`.
        let dst2 = ctx
            .storage("self-test output 2", bytes.len() as u64)
            .unwrap();
        let several: Vec<Dispatch> = (0..4)
            .map(|k| Dispatch {
                push: push(&src, &dst2, k * 320, n),
                groups: [5, 1, 1],
            })
            .collect();
        let seconds = ctx.run(&kernel, &several).unwrap();
        assert!(seconds.is_finite() && seconds >= 0.0, "{seconds} s");
        assert_eq!(words(&ctx.read(&dst2).unwrap()), want);
        assert_eq!(ctx.run(&kernel, &[]).unwrap(), 0.0);
        assert_quiet(&ctx);
    }

    /// The committed shaders carry the IEEE float controls, once each.
    #[test]
    fn shaders_declare_float_controls() {
        for spv in [
            &include_bytes!("../../shaders/trace.spv")[..],
            &include_bytes!("../../shaders/selftest.spv")[..],
        ] {
            let words = spirv_words(spv);
            let (mut modes, mut caps) = (Vec::new(), Vec::new());
            let mut at = 5;
            while at < words.len() {
                let (len, op) = ((words[at] >> 16) as usize, words[at] & 0xffff);
                match op {
                    16 => modes.push((words[at + 2], words.get(at + 3).copied())),
                    17 => caps.push(words[at + 1]),
                    _ => {}
                }
                at += len;
            }
            for m in [SIGNED_ZERO_INF_NAN_PRESERVE, ROUNDING_MODE_RTE] {
                assert_eq!(caps.iter().filter(|&&c| c == m.1).count(), 1);
                for w in [32, 64] {
                    assert_eq!(modes.iter().filter(|&&x| x == (m.0, Some(w))).count(), 1);
                }
            }
        }
    }

    /// Buffers are reached by address, not through descriptors, so one
    /// larger than a device's `maxStorageBufferRange` (128 MiB on lavapipe,
    /// as on many GPUs) works: the last items of a 160 MiB buffer.
    #[test]
    fn buffers_beyond_the_storage_range_limit() {
        let Some(ctx) = context() else { return };
        let n: u32 = 40 << 20;
        let bytes: Vec<u8> = (0..n).flat_map(|i| i.to_le_bytes()).collect();
        let src = ctx.upload("large input", &bytes).unwrap();
        let dst = ctx.storage("large output", bytes.len() as u64).unwrap();
        let kernel = selftest(&ctx);
        let base = n - 1000;
        let run = [Dispatch {
            push: push(&src, &dst, base, n),
            groups: [1000u32.div_ceil(64), 1, 1],
        }];
        ctx.run(&kernel, &run).unwrap();
        let out = words(&ctx.read(&dst).unwrap());
        for i in base..n {
            assert_eq!(out[i as usize], 2 * i + 1, "item {i}");
        }
        assert_quiet(&ctx);
    }

    #[test]
    fn write_then_read() {
        let Some(ctx) = context() else { return };
        let buf = ctx.storage("scratch", 100).unwrap();
        assert_eq!(ctx.read(&buf).unwrap(), vec![0; 100]);
        ctx.write(&buf, 10, &[1, 2, 3, 4, 5]).unwrap();
        let mut want = vec![0u8; 100];
        want[10..15].copy_from_slice(&[1, 2, 3, 4, 5]);
        assert_eq!(ctx.read(&buf).unwrap(), want);
        ctx.write(&buf, 97, &[9, 9, 9]).unwrap();
        want[97..].fill(9);
        assert_eq!(ctx.read(&buf).unwrap(), want);

        let empty = ctx.upload("empty", &[]).unwrap();
        assert_eq!(ctx.read(&empty).unwrap(), vec![0; 16]);
        let small = ctx.upload("small", &[7, 7, 7]).unwrap();
        assert_eq!(
            ctx.read(&small).unwrap(),
            vec![7, 7, 7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
        );
        assert_quiet(&ctx);
    }

    #[test]
    fn too_large_is_refused_before_allocating() {
        let Some(ctx) = context() else { return };
        let limit = ctx.max_buffer_bytes();
        assert!(limit > 0 && limit < u64::MAX);
        let before = ctx.allocated_bytes();
        match ctx.storage("huge", limit + 1) {
            Err(GpuError::TooLarge {
                what,
                bytes,
                limit: l,
            }) => {
                assert_eq!((what.as_str(), bytes, l), ("huge", limit + 1, limit));
            }
            Err(e) => panic!("expected TooLarge, got {e}"),
            Ok(_) => panic!("expected TooLarge, got a buffer"),
        }
        assert_eq!(ctx.allocated_bytes(), before);
        assert_quiet(&ctx);
    }

    /// A run that outlasts the timeout is an error, and what is dropped
    /// meanwhile waits for the GPU instead of being freed under it.
    #[test]
    fn timeout_is_an_error_and_recoverable() {
        let Some(mut ctx) = context() else { return };
        let n = 1u32 << 20;
        let bytes: Vec<u8> = (0..n).flat_map(|x| x.to_le_bytes()).collect();
        let src = ctx.upload("timeout input", &bytes).unwrap();
        let dst = ctx.storage("timeout output", bytes.len() as u64).unwrap();
        let kernel = selftest(&ctx);
        // Enough work that no device finishes it between the submission and
        // a wait of zero seconds: a quarter of a second of it, as timed
        // (each dispatch writes the same output).
        let one = Dispatch {
            push: push(&src, &dst, 0, n),
            groups: [n / 64, 1, 1],
        };
        // GPU seconds (a context's device has timestamps).
        let timed = ctx.run(&kernel, &vec![one.clone(); 64]).unwrap();
        assert!(timed > 0.0, "64 dispatches timed at {timed} s");
        let count = (64.0 * 0.25 / timed).clamp(64.0, 65536.0) as usize;
        let run = vec![one; count];
        ctx.set_timeout(0.0);
        match ctx.run(&kernel, &run) {
            Ok(_) => panic!(
                "a run of {count} dispatches ({timed} s for 64) finished within a zero timeout"
            ),
            Err(GpuError::Timeout { seconds }) => assert_eq!(seconds, 0.0),
            Err(e) => panic!("expected a timeout, got {e}"),
        }
        drop(kernel);
        drop(src);
        ctx.set_timeout(DEFAULT_TIMEOUT_S);
        let out = words(&ctx.read(&dst).unwrap());
        assert!(out.iter().zip(0..).all(|(&y, x)| y == 2 * x + 1));
        assert_eq!(ctx.allocated_bytes(), dst.held);
        assert_quiet(&ctx);
    }

    /// Makes sure `take_messages` really reports: a push-constant range
    /// shorter than the shader's block is a validation error.
    #[test]
    fn validation_messages_are_collected() {
        let Some(ctx) = validating_context() else {
            return;
        };
        let spirv = spirv_words(include_bytes!("../../shaders/selftest.spv"));
        drop(ctx.kernel(&spirv, 16));
        let messages = ctx.take_messages();
        assert!(
            messages.iter().any(|m| m.starts_with("ERROR VALIDATION: ")),
            "{messages:?}"
        );
        assert!(ctx.take_messages().is_empty());
    }

    /// The (mode, width) pairs of `spirv`'s execution modes and its
    /// capabilities, in order.
    fn modes_and_caps(spirv: &[u32]) -> (Vec<(u32, u32)>, Vec<u32>) {
        let (mut modes, mut caps, mut at) = (Vec::new(), Vec::new(), 5);
        while at < spirv.len() {
            let (len, op) = ((spirv[at] >> 16) as usize, spirv[at] & 0xffff);
            match op {
                16 if len == 4 => modes.push((spirv[at + 2], spirv[at + 3])),
                17 => caps.push(spirv[at + 1]),
                _ => {}
            }
            at += len;
        }
        (modes, caps)
    }

    #[test]
    fn extra_float_controls_are_declared_once_per_width() {
        let spirv = spirv_words(include_bytes!("../../shaders/selftest.spv"));
        let (modes0, caps0) = modes_and_caps(&spirv);
        // The committed SPIR-V carries with_float_controls' modes.
        for m in [SIGNED_ZERO_INF_NAN_PRESERVE.0, ROUNDING_MODE_RTE.0] {
            assert!(modes0.contains(&(m, 32)) && modes0.contains(&(m, 64)));
        }
        assert!(!caps0.contains(&DENORM_PRESERVE.1));
        let out = with_modes(
            &spirv,
            &[
                (DENORM_PRESERVE, 32),
                (DENORM_PRESERVE, 64),
                (ROUNDING_MODE_RTE, 16),
            ],
        );
        let (modes, caps) = modes_and_caps(&out);
        let added: Vec<_> = modes.iter().filter(|m| !modes0.contains(m)).collect();
        assert_eq!(
            added,
            [
                &(DENORM_PRESERVE.0, 32),
                &(DENORM_PRESERVE.0, 64),
                &(ROUNDING_MODE_RTE.0, 16)
            ]
        );
        // Each capability once: RoundingModeRTE was there already.
        for c in [DENORM_PRESERVE.1, ROUNDING_MODE_RTE.1] {
            assert_eq!(caps.iter().filter(|&&k| k == c).count(), 1);
        }
        assert_eq!(out.len(), spirv.len() + 3 * 4 + 2);
        // Patching again adds nothing.
        assert_eq!(
            with_modes(&out, &[(DENORM_PRESERVE, 32), (ROUNDING_MODE_RTE, 64)]),
            out
        );
    }

    /// The validation layer (spirv-val) accepts a module with every extra
    /// mode declared; on a device without them (lavapipe) it says only that
    /// the device lacks them, where one has them it says nothing.
    #[test]
    fn modules_with_extra_float_controls_are_valid_spirv() {
        let Some(ctx) = validating_context() else {
            return;
        };
        let spirv = spirv_words(include_bytes!("../../shaders/selftest.spv"));
        let extra = [
            (DENORM_PRESERVE, 32),
            (DENORM_PRESERVE, 64),
            (ROUNDING_MODE_RTE, 16),
        ];
        let patched = with_modes(&spirv, &extra);
        let kernel = ctx.kernel(&patched, 24);
        let messages = ctx.take_messages();
        assert!(kernel.is_ok(), "{messages:?}");
        let offered = extra.iter().all(|m| ctx.modes.contains(m));
        for m in &messages {
            assert!(
                !offered && m.contains("DenormPreserve") && !m.contains("not valid"),
                "{m}"
            );
        }
        // The check can fail: a malformed capability is reported.
        drop(ctx.kernel(&with_modes(&spirv, &[((DENORM_PRESERVE.0, 9999), 32)]), 24));
        assert!(ctx.take_messages().iter().any(|m| m.contains("not valid")));
    }

    #[test]
    fn device_modes_follow_the_independence_rules() {
        use vk::ShaderFloatControlsIndependence as Ind;
        let props = |denorm: [bool; 3], d_ind, rte16: bool, r_ind| {
            let b = |x: bool| if x { vk::TRUE } else { vk::FALSE };
            device_modes(&vk::PhysicalDeviceVulkan12Properties {
                shader_denorm_preserve_float16: b(denorm[0]),
                shader_denorm_preserve_float32: b(denorm[1]),
                shader_denorm_preserve_float64: b(denorm[2]),
                denorm_behavior_independence: d_ind,
                shader_rounding_mode_rte_float16: b(rte16),
                shader_rounding_mode_rte_float32: vk::TRUE,
                shader_rounding_mode_rte_float64: vk::TRUE,
                rounding_mode_independence: r_ind,
                ..Default::default()
            })
        };
        let dp = |w| (DENORM_PRESERVE, w);
        let rte = |w| (ROUNDING_MODE_RTE, w);
        // Independent widths: the ones that preserve; no 16-bit rounding.
        assert_eq!(
            props([false, true, true], Ind::ALL, true, Ind::ALL),
            [dp(32), dp(64)]
        );
        assert_eq!(
            props([true, true, false], Ind::ALL, false, Ind::ALL),
            [dp(32)]
        );
        // 16 and 64 bits set together: both or neither.
        assert_eq!(
            props(
                [false, true, true],
                Ind::TYPE_32_ONLY,
                true,
                Ind::TYPE_32_ONLY
            ),
            [dp(32), rte(16)]
        );
        assert_eq!(
            props([true, true, true], Ind::TYPE_32_ONLY, false, Ind::ALL),
            [dp(32), dp(16), dp(64)]
        );
        // All widths together: all or nothing.
        assert_eq!(props([false, true, true], Ind::NONE, false, Ind::ALL), []);
        assert_eq!(
            props([true, true, true], Ind::NONE, true, Ind::NONE),
            [dp(16), dp(32), dp(64), rte(16)]
        );
        // lavapipe's case: nothing preserves; nothing is added.
        assert_eq!(props([false; 3], Ind::ALL, false, Ind::ALL), []);
    }

    #[test]
    fn buffers_and_kernels_outlive_their_context() {
        let Some(ctx) = context() else { return };
        let buf = ctx.storage("survivor", 64).unwrap();
        let kernel = selftest(&ctx);
        let held = ctx.allocated_bytes();
        assert!(held >= 64);
        assert_quiet(&ctx);
        drop(ctx);
        drop(kernel);
        drop(buf);
    }
}
