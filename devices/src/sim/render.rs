//! Offscreen RGB-D rendering of the simulated scene with wgpu.
//!
//! One render pass draws every primitive of a [`Scene`] (triangulated on the
//! CPU each frame: the scene is a few dozen primitives) into an RGBA8 colour
//! target and an R32Float target holding the optical-frame depth z in metres
//! (the GL backend cannot copy a depth texture, so depth is written as a
//! colour), with a Depth32 buffer for the z-test. Both are read back to the
//! CPU: colour as 8-bit RGB, depth as 16-bit millimetres (0 = no return).
//!
//! Camera convention: the optical frame has x right, y down, z forward;
//! pinhole intrinsics in pixels with OpenCV's convention that pixel (i, j)'s
//! centre is at (u, v) = (i, j). Runs headless on any adapter wgpu finds —
//! Vulkan (lavapipe on a machine without a GPU) or GL.

use nalgebra::{Isometry3, Matrix4, Point3, Vector3};

pub use wgpu::Backends;

mod mesh;

use super::objects::Primitive;
use crate::error::{DeviceError, Result};
use crate::types::Intrinsics;
use mesh::Mesh;

/// One coloured primitive of the scene, in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScenePart {
    pub primitive: Primitive,
    pub part_in_world: Isometry3<f64>,
    pub color_rgb: [u8; 3],
}

/// What a camera sees: a list of parts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    pub parts: Vec<ScenePart>,
}

/// A rendered image pair, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdImage {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    pub depth_mm: Vec<u16>,
}

const NEAR_M: f32 = 0.03;
const FAR_M: f32 = 4.0;

const SHADER: &str = r"
struct Camera {
    view_proj: mat4x4<f32>,
    view: mat4x4<f32>,
    light_dir: vec4<f32>,
};
@group(0) @binding(0) var<uniform> cam: Camera;

struct VsIn {
    @location(0) pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec3<f32>,
};
struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) color: vec3<f32>,
    @location(2) view_z: f32,
};

@vertex
fn vs(v: VsIn) -> VsOut {
    var o: VsOut;
    o.clip = cam.view_proj * vec4<f32>(v.pos, 1.0);
    o.view_z = (cam.view * vec4<f32>(v.pos, 1.0)).z;
    o.normal = v.normal;
    o.color = v.color;
    return o;
}

struct FsOut {
    @location(0) color: vec4<f32>,
    @location(1) depth: f32,
};

@fragment
fn fs(i: VsOut) -> FsOut {
    let n = normalize(i.normal);
    let lambert = abs(dot(n, -cam.light_dir.xyz));
    var o: FsOut;
    o.color = vec4<f32>(i.color * (0.35 + 0.65 * lambert), 1.0);
    o.depth = i.view_z;
    return o;
}
";

/// One view's targets, its camera uniform and where it lands in the
/// readback buffer.
#[derive(Debug)]
struct ViewTargets {
    color: wgpu::Texture,
    depth_color: wgpu::Texture,
    color_view: wgpu::TextureView,
    depth_color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    uniform: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
}

/// One camera of a [`Renderer::render_views`] batch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    pub intrinsics: Intrinsics,
    /// The optical frame in the world.
    pub camera_in_world: Isometry3<f64>,
}

/// A headless wgpu renderer for one image size. It keeps its GPU buffers,
/// targets and the primitives' meshes between frames; a frame uploads the
/// scene's vertices once for every view, records one pass per view and one
/// copy per target into a single submission, and maps the readback once.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    bind_group_layout: wgpu::BindGroupLayout,
    views: Vec<ViewTargets>,
    readback: Option<wgpu::Buffer>,
    readback_views: usize,
    vertices: Option<wgpu::Buffer>,
    vertex_capacity: u64,
    indices: Option<wgpu::Buffer>,
    index_capacity: u64,
    width: u32,
    height: u32,
    row_bytes: u32,
    adapter_name: String,
    meshes: Vec<Mesh>,
    vertex_scratch: Vec<f32>,
    index_scratch: Vec<u32>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("adapter", &self.adapter_name)
            .field("width", &self.width)
            .field("height", &self.height)
            .finish_non_exhaustive()
    }
}

fn unavailable(reason: impl Into<String>) -> DeviceError {
    DeviceError::Unavailable {
        device: "sim camera renderer".into(),
        reason: reason.into().into(),
    }
}

/// Grows `buffer` to hold `needed` bytes (power-of-two capacity).
fn ensure_buffer(
    device: &wgpu::Device,
    buffer: &mut Option<wgpu::Buffer>,
    capacity: &mut u64,
    needed: u64,
    usage: wgpu::BufferUsages,
    label: &str,
) {
    let needed = needed.max(64).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
    if buffer.is_none() || *capacity < needed {
        let cap = needed.next_power_of_two();
        *buffer = Some(device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: cap,
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }));
        *capacity = cap;
    }
}

/// `x` rounded half away from zero and clamped to 1..=65535 (NaN → 0):
/// `x.round().clamp(1.0, 65535.0) as u16` bit for bit, without the libm
/// call (`round` is not an instruction on baseline x86-64) and without a
/// branch on the fraction (a coin flip per pixel the predictor misses).
#[inline]
pub(crate) fn round_mm(x: f64) -> u16 {
    if x.is_nan() {
        return 0;
    }
    // Clamping first rounds the same: everything below 1.5 ends at 1.
    let c = x.clamp(1.0, 65535.0);
    // 1 ≤ c ≤ 65535: truncation is exact and so is c − t.
    let t = c as u32;
    (t + u32::from(c - f64::from(t) >= 0.5)) as u16
}

impl Renderer {
    /// A renderer on the first adapter of Vulkan or GL (software ones
    /// included). A clear error when there is none.
    pub fn new(width: u32, height: u32) -> Result<Self> {
        Self::with_backends(width, height, wgpu::Backends::VULKAN | wgpu::Backends::GL)
    }

    /// As [`Self::new`] with the backends to try.
    pub fn with_backends(width: u32, height: u32, backends: wgpu::Backends) -> Result<Self> {
        if width == 0 || height == 0 || width > 4096 || height > 4096 {
            return Err(DeviceError::Config {
                what: "sim camera".into(),
                reason: format!("image size {width} × {height} must be within 1..=4096"),
            });
        }
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = backends;
        let instance = wgpu::Instance::new(desc);
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::LowPower,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..wgpu::RequestAdapterOptions::default()
        }))
        .map_err(|e| {
            unavailable(format!(
                "no graphics adapter ({e}); install mesa-vulkan-drivers for software Vulkan"
            ))
        })?;
        let adapter_name = adapter.get_info().name;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("sim camera"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits::downlevel_defaults(),
            ..wgpu::DeviceDescriptor::default()
        }))
        .map_err(|e| unavailable(format!("{adapter_name}: {e}")))?;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("sim camera shader"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let layout_entry = wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let bind_group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("camera"),
            entries: &[layout_entry],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("sim camera"),
            bind_group_layouts: &[Some(&bind_group_layout)],
            immediate_size: 0,
        });
        let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x3];
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("sim camera"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs"),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: 36,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attributes,
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None,
                ..wgpu::PrimitiveState::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: wgpu::TextureFormat::Depth32Float,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: wgpu::StencilState::default(),
                bias: wgpu::DepthBiasState::default(),
            }),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs"),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                targets: &[
                    Some(wgpu::ColorTargetState {
                        format: wgpu::TextureFormat::Rgba8Unorm,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    }),
                    Some(wgpu::ColorTargetState {
                        format: wgpu::TextureFormat::R32Float,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    }),
                ],
            }),
            multiview_mask: None,
            cache: None,
        });
        let row_bytes = (width * 4).div_ceil(256) * 256;
        let mut renderer = Self {
            device,
            queue,
            pipeline,
            bind_group_layout,
            views: Vec::new(),
            readback: None,
            readback_views: 0,
            vertices: None,
            vertex_capacity: 0,
            indices: None,
            index_capacity: 0,
            width,
            height,
            row_bytes,
            adapter_name,
            meshes: Vec::new(),
            vertex_scratch: Vec::new(),
            index_scratch: Vec::new(),
        };
        renderer.ensure_views(1);
        Ok(renderer)
    }

    /// The adapter in use (e.g. "llvmpipe (LLVM 15.0.6, 256 bits)").
    pub fn adapter_name(&self) -> &str {
        &self.adapter_name
    }

    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Targets and readback room for `n` views (kept for later frames).
    fn ensure_views(&mut self, n: usize) {
        let (width, height) = (self.width, self.height);
        while self.views.len() < n {
            let device = &self.device;
            let target = |format, usage, label| {
                device.create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width,
                        height,
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
            };
            let copy = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
            let color = target(wgpu::TextureFormat::Rgba8Unorm, copy, "colour");
            let depth_color = target(wgpu::TextureFormat::R32Float, copy, "depth as colour");
            let depth = target(
                wgpu::TextureFormat::Depth32Float,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
                "z-buffer",
            );
            let uniform = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("camera uniform"),
                size: 144,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("camera"),
                layout: &self.bind_group_layout,
                entries: &[wgpu::BindGroupEntry {
                    binding: 0,
                    resource: uniform.as_entire_binding(),
                }],
            });
            let view = |t: &wgpu::Texture| t.create_view(&wgpu::TextureViewDescriptor::default());
            self.views.push(ViewTargets {
                color_view: view(&color),
                depth_color_view: view(&depth_color),
                depth_view: view(&depth),
                color,
                depth_color,
                uniform,
                bind_group,
            });
        }
        if self.readback.is_none() || self.readback_views < n {
            self.readback = Some(self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size: 2 * n as u64 * self.plane_bytes(),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
            self.readback_views = n;
        }
    }

    /// Bytes of one read-back target (rows padded to 256).
    fn plane_bytes(&self) -> u64 {
        u64::from(self.row_bytes) * u64::from(self.height)
    }

    /// Renders `scene` from a camera whose optical frame is
    /// `camera_in_world`.
    pub fn render(
        &mut self,
        scene: &Scene,
        intrinsics: &Intrinsics,
        camera_in_world: &Isometry3<f64>,
    ) -> Result<RgbdImage> {
        let view = View {
            intrinsics: *intrinsics,
            camera_in_world: *camera_in_world,
        };
        let mut out = Vec::with_capacity(1);
        self.render_views(scene, std::slice::from_ref(&view), &mut out)?;
        out.pop().ok_or_else(|| unavailable("no image rendered"))
    }

    /// Renders `scene` from every view (all of this renderer's size) in one
    /// submission; the images are appended to `out` in the order of
    /// `views`.
    pub fn render_views(
        &mut self,
        scene: &Scene,
        views: &[View],
        out: &mut Vec<RgbdImage>,
    ) -> Result<()> {
        for v in views {
            let k = &v.intrinsics;
            if k.width != self.width || k.height != self.height {
                return Err(DeviceError::Config {
                    what: "sim camera".into(),
                    reason: format!(
                        "intrinsics are {} × {}, the renderer {} × {}",
                        k.width, k.height, self.width, self.height
                    ),
                });
            }
        }
        if views.is_empty() {
            return Ok(());
        }
        self.ensure_views(views.len());
        self.upload_scene(scene);
        let (Some(vertices), Some(indices), Some(readback)) =
            (&self.vertices, &self.indices, &self.readback)
        else {
            return Err(unavailable("scene buffers"));
        };
        let n_indices = self.index_scratch.len() as u32;
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        let plane = self.plane_bytes();
        for (i, (v, t)) in views.iter().zip(&self.views).enumerate() {
            let camera_in_world = &v.camera_in_world;
            let view: Matrix4<f64> = camera_in_world.inverse().to_homogeneous();
            let proj = projection(&v.intrinsics);
            let view_proj = proj * view.cast::<f32>();
            let light = camera_in_world.rotation * Vector3::new(0.3, 0.6, 1.0).normalize();
            let mut uniform = [0f32; 36];
            uniform[..16].copy_from_slice(view_proj.as_slice());
            uniform[16..32].copy_from_slice(view.cast::<f32>().as_slice());
            uniform[32..35].copy_from_slice(&[light.x as f32, light.y as f32, light.z as f32]);
            self.queue
                .write_buffer(&t.uniform, 0, bytemuck::cast_slice(&uniform));
            {
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("scene"),
                    color_attachments: &[
                        Some(wgpu::RenderPassColorAttachment {
                            view: &t.color_view,
                            depth_slice: None,
                            resolve_target: None,
                            ops: wgpu::Operations {
                                load: wgpu::LoadOp::Clear(wgpu::Color {
                                    r: 0.55,
                                    g: 0.60,
                                    b: 0.66,
                                    a: 1.0,
                                }),
                                store: wgpu::StoreOp::Store,
                            },
                        }),
                        Some(wgpu::RenderPassColorAttachment {
                            view: &t.depth_color_view,
                            depth_slice: None,
                            resolve_target: None,
                            ops: wgpu::Operations {
                                load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                                store: wgpu::StoreOp::Store,
                            },
                        }),
                    ],
                    depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                        view: &t.depth_view,
                        depth_ops: Some(wgpu::Operations {
                            load: wgpu::LoadOp::Clear(1.0),
                            store: wgpu::StoreOp::Discard,
                        }),
                        stencil_ops: None,
                    }),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, &t.bind_group, &[]);
                pass.set_vertex_buffer(0, vertices.slice(..));
                pass.set_index_buffer(indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..n_indices, 0, 0..1);
            }
            for (j, tex) in [&t.color, &t.depth_color].into_iter().enumerate() {
                encoder.copy_texture_to_buffer(
                    wgpu::TexelCopyTextureInfo {
                        texture: tex,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    wgpu::TexelCopyBufferInfo {
                        buffer: readback,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset: (2 * i + j) as u64 * plane,
                            bytes_per_row: Some(self.row_bytes),
                            rows_per_image: Some(self.height),
                        },
                    },
                    wgpu::Extent3d {
                        width: self.width,
                        height: self.height,
                        depth_or_array_layers: 1,
                    },
                );
            }
        }
        self.queue.submit([encoder.finish()]);
        let slice = readback.slice(..2 * views.len() as u64 * plane);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| unavailable(format!("device lost: {e}")))?;
        rx.recv()
            .map_err(|_| unavailable("readback never completed"))?
            .map_err(|e| unavailable(format!("readback: {e}")))?;
        {
            let data = slice
                .get_mapped_range()
                .map_err(|e| unavailable(format!("readback: {e}")))?;
            let (w, h) = (self.width as usize, self.height as usize);
            let row = self.row_bytes as usize;
            let plane = plane as usize;
            for i in 0..views.len() {
                let color = &data[2 * i * plane..(2 * i + 1) * plane];
                let depth = &data[(2 * i + 1) * plane..(2 * i + 2) * plane];
                out.push(RgbdImage {
                    width: self.width,
                    height: self.height,
                    rgb: unpack_rgb(color, w, h, row),
                    depth_mm: unpack_depth_mm(depth, w, h, row),
                });
            }
        }
        readback.unmap();
        Ok(())
    }

    /// Transforms every part's cached mesh into the world and uploads the
    /// vertices and indices.
    fn upload_scene(&mut self, scene: &Scene) {
        self.vertex_scratch.clear();
        self.index_scratch.clear();
        for part in &scene.parts {
            let mesh = match self
                .meshes
                .iter()
                .position(|m| m.primitive == part.primitive)
            {
                Some(i) => &self.meshes[i],
                None => {
                    self.meshes.push(Mesh::new(part.primitive));
                    &self.meshes[self.meshes.len() - 1]
                }
            };
            let base = (self.vertex_scratch.len() / 9) as u32;
            let c = part.color_rgb.map(|v| f32::from(v) / 255.0);
            for (p, n) in &mesh.vertices {
                push_vertex(&mut self.vertex_scratch, &part.part_in_world, p, n, c);
            }
            self.index_scratch
                .extend(mesh.indices.iter().map(|i| base + i));
        }
        let vertex_bytes: &[u8] = bytemuck::cast_slice(&self.vertex_scratch);
        let index_bytes: &[u8] = bytemuck::cast_slice(&self.index_scratch);
        ensure_buffer(
            &self.device,
            &mut self.vertices,
            &mut self.vertex_capacity,
            vertex_bytes.len() as u64,
            wgpu::BufferUsages::VERTEX,
            "scene vertices",
        );
        ensure_buffer(
            &self.device,
            &mut self.indices,
            &mut self.index_capacity,
            index_bytes.len() as u64,
            wgpu::BufferUsages::INDEX,
            "scene indices",
        );
        // wgpu writes whole 4-byte words; both are f32 / u32 arrays.
        if let Some(b) = &self.vertices
            && !vertex_bytes.is_empty()
        {
            self.queue.write_buffer(b, 0, vertex_bytes);
        }
        if let Some(b) = &self.indices
            && !index_bytes.is_empty()
        {
            self.queue.write_buffer(b, 0, index_bytes);
        }
    }
}

/// RGBA8 rows (padded to `row` bytes) → packed RGB8.
fn unpack_rgb(data: &[u8], w: usize, h: usize, row: usize) -> Vec<u8> {
    let mut rgb = vec![0u8; w * h * 3];
    for (dst, src) in rgb.chunks_exact_mut(3 * w).zip(data.chunks(row)) {
        for (d, s) in dst.chunks_exact_mut(3).zip(src[..4 * w].chunks_exact(4)) {
            d[0] = s[0];
            d[1] = s[1];
            d[2] = s[2];
        }
    }
    rgb
}

/// R32Float rows of optical-frame z in metres → millimetres (0 = none).
fn unpack_depth_mm(data: &[u8], w: usize, h: usize, row: usize) -> Vec<u16> {
    let mut depth_mm = vec![0u16; w * h];
    for (dst, src) in depth_mm.chunks_exact_mut(w).zip(data.chunks(row)) {
        for (d, b) in dst.iter_mut().zip(src[..4 * w].chunks_exact(4)) {
            let z = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            if z > 0.0 {
                *d = round_mm(f64::from(z) * 1000.0);
            }
        }
    }
    depth_mm
}

/// Clip coordinates from the optical frame for a pinhole camera (wgpu: NDC
/// y up, z in [0, 1]; pixel (i, j)'s centre at (u, v) = (i, j)).
fn projection(k: &Intrinsics) -> Matrix4<f32> {
    let (w, h) = (k.width as f32, k.height as f32);
    let (fx, fy) = (k.fx as f32, k.fy as f32);
    let (cx, cy) = (k.cx as f32 + 0.5, k.cy as f32 + 0.5);
    let (n, f) = (NEAR_M, FAR_M);
    Matrix4::new(
        2.0 * fx / w,
        0.0,
        2.0 * cx / w - 1.0,
        0.0,
        0.0,
        -2.0 * fy / h,
        1.0 - 2.0 * cy / h,
        0.0,
        0.0,
        0.0,
        f / (f - n),
        -f * n / (f - n),
        0.0,
        0.0,
        1.0,
        0.0,
    )
}

fn push_vertex(
    out: &mut Vec<f32>,
    iso: &Isometry3<f64>,
    p: &Vector3<f64>,
    n: &Vector3<f64>,
    c: [f32; 3],
) {
    let pw = iso.transform_point(&Point3::from(*p));
    let nw = iso.rotation * n;
    out.extend_from_slice(&[
        pw.x as f32,
        pw.y as f32,
        pw.z as f32,
        nw.x as f32,
        nw.y as f32,
        nw.z as f32,
        c[0],
        c[1],
        c[2],
    ]);
}
