//! What is uploaded once and drawn in many frames: meshes (with their shadow proxies),
//! materials and their mip-mapped textures, and the samplers and one-texel fallbacks that
//! bind groups share.

use std::sync::Arc;

use glam::DVec3;
use photopose_io::Invalid;
use wgpu::util::DeviceExt;

use super::binding::res_view;
use super::buffer_types::{MaterialU, Vertex};
use super::pipelines::MaterialKind;
use super::{GpuContext, GpuError};
use crate::mesh::{Material, Mesh};

/// Meshes with more triangles cast their shadow from a copy simplified to about this many.
const SHADOW_PROXY_TRIANGLES: usize = 8_192;
/// The shadow proxy stays within this fraction of the mesh's diameter (0.05%:
/// 0.05 mm on a 100 mm part, below a shadow-map texel of the fitted frustum).
const SHADOW_PROXY_ERROR: f64 = 5e-4;

#[derive(Debug, Clone)]
pub struct SurfaceLayer {
    /// Albedo variation, sRGB-encoded; multiplies the material's base colour.
    pub albedo: image::RgbaImage,
    /// Roughness factor, linear 0..255 for 0..1; multiplies the material's roughness.
    pub roughness: image::GrayImage,
    /// Tangent-space normal map, (n + 1) / 2: x along the image's columns (+u), y along its
    /// rows (+v), z out of the surface (as [`photopose_texture::maps`] writes them).
    pub normal: image::RgbaImage,
}

impl SurfaceMaps {
    /// Maps made by the texture crate: one set (every orientation) or three (up-skin,
    /// walls, down-skin, in that order). Albedo and roughness are absolute, so use them with
    /// [`MaterialDesc::textured_metal`] (base colour and roughness factors of 1).
    pub fn from_texture(sets: &[photopose_texture::maps::MapSet]) -> Result<Self, GpuError> {
        use photopose_texture::pbf::Skin;
        let ok = match sets {
            [_] => true,
            [a, b, c] => (a.skin, b.skin, c.skin) == (Skin::Up, Skin::Wall, Skin::Down),
            _ => false,
        };
        if !ok || sets.iter().any(|s| s.size != sets[0].size || s.texel_mm != sets[0].texel_mm) {
            let message = "surface maps: give one set, or up, wall and down sets of one size and texel";
            return Err(Invalid::new("surface maps", message).into());
        }
        let layers = sets
            .iter()
            .map(|s| SurfaceLayer {
                albedo: s.albedo_image(),
                roughness: s.roughness_image(),
                normal: s.normal_image(),
            })
            .collect();
        Ok(Self { layers, mm_per_texel: sets[0].texel_mm, normal_strength: 1.0 })
    }
}

/// Surface maps applied by triplanar projection in model millimetres: one layer for every
/// orientation, or three (up-skin, walls, down-skin) blended by the model-frame normal
/// against the build direction +z.
#[derive(Debug, Clone)]
pub struct SurfaceMaps {
    /// One or three layers.
    pub layers: Vec<SurfaceLayer>,
    /// Physical size of a texel, mm.
    pub mm_per_texel: f64,
    /// Scale of the normal map's tangential components (1 = as stored).
    pub normal_strength: f32,
}

/// A material description to upload.
#[derive(Debug, Clone)]
pub struct MaterialDesc {
    /// Linear base colour (for metals, F0).
    pub base_color: [f32; 3],
    /// Metalness 0..1.
    pub metallic: f32,
    /// Perceptual roughness 0..1.
    pub roughness: f32,
    /// Base-colour texture sampled with the mesh's UVs (sRGB RGBA8).
    pub base_color_texture: Option<Arc<image::RgbaImage>>,
    /// Triplanar surface maps (used instead of UVs; CAD meshes have none).
    pub maps: Option<SurfaceMaps>,
}

impl MaterialDesc {
    /// As-built Ti-64: F0 about (0.54, 0.50, 0.45) linear, fully metallic, rough.
    pub fn ti64() -> Self {
        Self { base_color: [0.54, 0.50, 0.45], metallic: 1.0, roughness: 0.45, base_color_texture: None, maps: None }
    }
    /// A metal whose colour and roughness come entirely from its surface maps (factors 1).
    pub fn textured_metal(maps: SurfaceMaps) -> Self {
        Self { base_color: [1.0; 3], metallic: 1.0, roughness: 1.0, base_color_texture: None, maps: Some(maps) }
    }
    /// A dielectric of one colour.
    pub fn matte(base_color: [f32; 3], roughness: f32) -> Self {
        Self { base_color, metallic: 0.0, roughness, base_color_texture: None, maps: None }
    }
    fn from_mesh_material(m: &Material, has_uvs: bool) -> Self {
        Self {
            base_color: [m.base_color[0], m.base_color[1], m.base_color[2]],
            metallic: m.metallic,
            roughness: m.roughness,
            base_color_texture: if has_uvs { m.base_color_texture.clone() } else { None },
            maps: None,
        }
    }
}

/// A material on the GPU.
pub struct GpuMaterial {
    pub(super) bind_group: wgpu::BindGroup,
    /// Which shader variant draws it.
    pub(super) kind: MaterialKind,
    /// Its factors and texture views, for variants that share the textures.
    pub(super) uniform: MaterialU,
    pub(super) views: [wgpu::TextureView; 3],
}

/// Factors on a material's roughness and on the size of its triplanar maps' texels, for a
/// variant that shares its textures ([`crate::gpu::Renderer::material_variant`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialVariant {
    /// Factor on the roughness.
    pub roughness_scale: f32,
    /// Factor on the physical size of a map texel (larger: coarser texture).
    pub texel_scale: f32,
}

impl Default for MaterialVariant {
    fn default() -> Self {
        Self { roughness_scale: 1.0, texel_scale: 1.0 }
    }
}

/// A mesh on the GPU, with its own materials: uploaded once, drawn in many frames.
pub struct GpuMesh {
    pub(super) vertices: wgpu::Buffer,
    pub(super) indices: wgpu::Buffer,
    pub(super) groups: Vec<(std::ops::Range<u32>, usize)>,
    pub(super) materials: Vec<GpuMaterial>,
    /// Bounding sphere in the model frame (centre, radius), for shadow frusta and the view's
    /// object rectangle.
    pub(super) sphere: (DVec3, f64),
    /// Bounding box in the model frame (min, max corners), for the view's object rectangle.
    pub(super) bbox: (DVec3, DVec3),
    pub(super) triangles: usize,
    /// Closed meshes are drawn with back faces culled.
    pub(super) closed: bool,
    /// What the shadow pass draws for large meshes: a simplified copy (vertices, indices,
    /// index count); `None` draws the mesh itself.
    pub(super) shadow_proxy: Option<(wgpu::Buffer, wgpu::Buffer, u32)>,
}

impl GpuMesh {
    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.triangles
    }

    /// Number of triangles the shadow pass draws (fewer than [`GpuMesh::triangles`] when a
    /// large mesh casts its shadow from a simplified copy).
    pub fn shadow_triangles(&self) -> usize {
        self.shadow_proxy.as_ref().map_or(self.triangles, |p| p.2 as usize / 3)
    }
}

/// The samplers bind groups share.
pub(super) struct Samplers {
    /// Bilinear, clamped (radiance, backgrounds).
    pub(super) linear: wgpu::Sampler,
    /// For textureGather of the G-buffer (a 2 x 2 footprint, no filtering).
    pub(super) gather: wgpu::Sampler,
    /// Trilinear, repeating (material textures and surface maps).
    pub(super) repeat: wgpu::Sampler,
    /// Depth comparison (the shadow map).
    pub(super) shadow: wgpu::Sampler,
}

impl Samplers {
    pub(super) fn new(d: &wgpu::Device) -> Self {
        let sampler = |address: wgpu::AddressMode, mip: wgpu::MipmapFilterMode| {
            d.create_sampler(&wgpu::SamplerDescriptor {
                address_mode_u: address,
                address_mode_v: address,
                address_mode_w: address,
                mag_filter: wgpu::FilterMode::Linear,
                min_filter: wgpu::FilterMode::Linear,
                mipmap_filter: mip,
                // No anisotropic filtering: llvmpipe implements it in software at great cost.
                anisotropy_clamp: 1,
                ..Default::default()
            })
        };
        Self {
            linear: sampler(wgpu::AddressMode::ClampToEdge, wgpu::MipmapFilterMode::Nearest),
            gather: d.create_sampler(&wgpu::SamplerDescriptor::default()),
            repeat: sampler(wgpu::AddressMode::Repeat, wgpu::MipmapFilterMode::Nearest),
            shadow: d.create_sampler(&wgpu::SamplerDescriptor {
                mag_filter: wgpu::FilterMode::Linear,
                min_filter: wgpu::FilterMode::Linear,
                compare: Some(wgpu::CompareFunction::LessEqual),
                ..Default::default()
            }),
        }
    }
}

/// One-texel textures bound where a material has no texture of its own.
pub(super) struct Fallbacks {
    /// White, sRGB (no base-colour texture; no background image).
    pub(super) white: wgpu::TextureView,
    /// White surface maps (albedo and roughness factors 1).
    pub(super) white_array: wgpu::TextureView,
    /// Flat normal maps.
    pub(super) flat_normal_array: wgpu::TextureView,
}

impl Fallbacks {
    pub(super) fn new(ctx: &GpuContext) -> Self {
        let one = |label, format, px: &[u8], array| upload_mipmapped(ctx, label, format, &[px], 1, 1, 4, array);
        Self {
            white: one("white", wgpu::TextureFormat::Rgba8UnormSrgb, &[255; 4], false),
            white_array: one("white arr", wgpu::TextureFormat::Rgba8UnormSrgb, &[255; 4], true),
            flat_normal_array: one("normal arr", wgpu::TextureFormat::Rgba8Unorm, &[128, 128, 255, 255], true),
        }
    }
}

/// Upload a texture with a full mip chain (box-filtered on the CPU): `layers` of `w` x `h`
/// texels of `bpp` bytes, viewed as an array when `array`.
#[allow(clippy::too_many_arguments)]
pub(super) fn upload_mipmapped(
    ctx: &GpuContext,
    label: &str,
    format: wgpu::TextureFormat,
    layers: &[&[u8]],
    w: u32,
    h: u32,
    bpp: u32,
    array: bool,
) -> wgpu::TextureView {
    let levels = 32 - w.max(h).leading_zeros();
    let mut data = Vec::new();
    // LayerMajor: every mip of layer 0, then layer 1, ...
    for px in layers {
        let mut cur = px.to_vec();
        let (mut cw, mut ch) = (w, h);
        for level in 0..levels {
            data.extend_from_slice(&cur);
            if level + 1 == levels {
                break;
            }
            let (nw, nh) = ((cw / 2).max(1), (ch / 2).max(1));
            let mut next = vec![0u8; (nw * nh * bpp) as usize];
            for y in 0..nh {
                for x in 0..nw {
                    for c in 0..bpp {
                        let mut sum = 0u32;
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            let sx = (2 * x + dx).min(cw - 1);
                            let sy = (2 * y + dy).min(ch - 1);
                            sum += cur[((sy * cw + sx) * bpp + c) as usize] as u32;
                        }
                        next[((y * nw + x) * bpp + c) as usize] = ((sum + 2) / 4) as u8;
                    }
                }
            }
            cur = next;
            (cw, ch) = (nw, nh);
        }
    }
    let tex = ctx.device.create_texture_with_data(
        &ctx.queue,
        &wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: layers.len() as u32 },
            mip_level_count: levels,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        &data,
    );
    tex.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(if array { wgpu::TextureViewDimension::D2Array } else { wgpu::TextureViewDimension::D2 }),
        ..Default::default()
    })
}

/// Uploads meshes and materials: the samplers and fallbacks their bind groups use (with
/// the material layout of [`super::pipelines::Layouts`]).
pub(super) struct Uploads {
    pub(super) samplers: Samplers,
    pub(super) fallbacks: Fallbacks,
}

impl Uploads {
    /// Upload a material (textures with mip chains); reuse it across frames and meshes.
    pub(super) fn upload_material(
        &self,
        ctx: &GpuContext,
        layout: &wgpu::BindGroupLayout,
        desc: &MaterialDesc,
    ) -> Result<GpuMaterial, GpuError> {
        let base_view = desc.base_color_texture.as_ref().map(|t| {
            upload_mipmapped(
                ctx,
                "base colour",
                wgpu::TextureFormat::Rgba8UnormSrgb,
                &[t.as_raw()],
                t.width(),
                t.height(),
                4,
                false,
            )
        });
        let mut tile_mm = 1.0f32;
        let mut layer_count = 1u32;
        let maps = match &desc.maps {
            Some(m) => {
                if m.layers.len() != 1 && m.layers.len() != 3 {
                    return Err(Invalid::new(
                        "maps.layers",
                        format!("surface maps need 1 or 3 layers, got {}", m.layers.len()),
                    )
                    .into());
                }
                let (w, h) = m.layers[0].albedo.dimensions();
                for l in &m.layers {
                    if l.albedo.dimensions() != (w, h)
                        || l.roughness.dimensions() != (w, h)
                        || l.normal.dimensions() != (w, h)
                    {
                        return Err(
                            Invalid::new("maps.layers", "every surface map of a set must have the same size").into()
                        );
                    }
                }
                if !(m.mm_per_texel > 0.0) {
                    return Err(Invalid::new(
                        "maps.mm_per_texel",
                        format!("mm_per_texel must be positive, got {}", m.mm_per_texel),
                    )
                    .into());
                }
                tile_mm = (m.mm_per_texel * w as f64) as f32;
                layer_count = m.layers.len() as u32;
                // Albedo (sRGB) and roughness (linear alpha) in one texture: one fetch for both.
                let surface: Vec<Vec<u8>> = m
                    .layers
                    .iter()
                    .map(|l| {
                        l.albedo
                            .pixels()
                            .zip(l.roughness.pixels())
                            .flat_map(|(a, r)| [a.0[0], a.0[1], a.0[2], r.0[0]])
                            .collect()
                    })
                    .collect();
                let surface: Vec<&[u8]> = surface.iter().map(|v| v.as_slice()).collect();
                let normal: Vec<&[u8]> = m.layers.iter().map(|l| l.normal.as_raw().as_slice()).collect();
                Some((
                    upload_mipmapped(ctx, "surface maps", wgpu::TextureFormat::Rgba8UnormSrgb, &surface, w, h, 4, true),
                    upload_mipmapped(ctx, "normal maps", wgpu::TextureFormat::Rgba8Unorm, &normal, w, h, 4, true),
                    m.normal_strength,
                ))
            }
            None => None,
        };
        let u = MaterialU {
            base_color: [desc.base_color[0], desc.base_color[1], desc.base_color[2], 1.0],
            metallic: desc.metallic,
            roughness: desc.roughness,
            tile_mm,
            normal_strength: maps.as_ref().map_or(1.0, |m| m.2),
            uv_texture: base_view.is_some() as u32,
            triplanar: maps.is_some() as u32,
            layer_count,
            _pad: 0,
        };
        let (a, n) = match &maps {
            Some((a, n, _)) => (a.clone(), n.clone()),
            None => (self.fallbacks.white_array.clone(), self.fallbacks.flat_normal_array.clone()),
        };
        let base = base_view.clone().unwrap_or_else(|| self.fallbacks.white.clone());
        let kind = MaterialKind { uv_texture: base_view.is_some(), triplanar: maps.is_some() };
        Ok(self.bind_material(ctx, layout, u, [base, a, n], kind))
    }

    /// A material of `base`'s textures with its factors changed by `v`: one uniform buffer
    /// and bind group, no texture upload.
    pub(super) fn material_variant(
        &self,
        ctx: &GpuContext,
        layout: &wgpu::BindGroupLayout,
        base: &GpuMaterial,
        v: MaterialVariant,
    ) -> Result<GpuMaterial, GpuError> {
        for (field, f) in [("roughness_scale", v.roughness_scale), ("texel_scale", v.texel_scale)] {
            if !(f > 0.0 && f.is_finite()) {
                return Err(Invalid::new(format!("material variant {field}"), format!("{f}: must be positive")).into());
            }
        }
        let u = MaterialU {
            roughness: base.uniform.roughness * v.roughness_scale,
            tile_mm: base.uniform.tile_mm * v.texel_scale,
            ..base.uniform
        };
        Ok(self.bind_material(ctx, layout, u, base.views.clone(), base.kind))
    }

    fn bind_material(
        &self,
        ctx: &GpuContext,
        layout: &wgpu::BindGroupLayout,
        u: MaterialU,
        views: [wgpu::TextureView; 3],
        kind: MaterialKind,
    ) -> GpuMaterial {
        let buf = ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("material"),
            contents: bytemuck::bytes_of(&u),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("material"),
            layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: res_view(&views[0]) },
                wgpu::BindGroupEntry { binding: 2, resource: res_view(&views[1]) },
                wgpu::BindGroupEntry { binding: 3, resource: res_view(&views[2]) },
                wgpu::BindGroupEntry { binding: 4, resource: wgpu::BindingResource::Sampler(&self.samplers.repeat) },
            ],
        });
        GpuMaterial { bind_group, kind, uniform: u, views }
    }

    /// Upload a mesh with its own materials. Meshes without normals get crease-angle
    /// (30 degree) normals, so CAD edges stay sharp.
    pub(super) fn upload_mesh(
        &self,
        ctx: &GpuContext,
        layout: &wgpu::BindGroupLayout,
        mesh: &Mesh,
    ) -> Result<GpuMesh, GpuError> {
        let owned;
        let mesh = if mesh.normals.is_some() {
            mesh
        } else {
            let mut m = mesh.clone();
            m.compute_normals(30.0);
            owned = m;
            &owned
        };
        let normals = mesh.normals.as_ref().expect("normals computed");
        let verts: Vec<Vertex> = (0..mesh.positions.len())
            .map(|i| Vertex {
                position: mesh.positions[i].to_array(),
                normal: normals[i].to_array(),
                uv: mesh.uvs.as_ref().map_or([0.0; 2], |u| u[i].to_array()),
            })
            .collect();
        let idx: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
        let d = &ctx.device;
        let materials = mesh
            .materials
            .iter()
            .map(|m| self.upload_material(ctx, layout, &MaterialDesc::from_mesh_material(m, mesh.uvs.is_some())))
            .collect::<Result<Vec<_>, _>>()?;
        let groups = mesh.groups.iter().map(|g| (g.start * 3..(g.start + g.count) * 3, g.material)).collect();
        let shadow_proxy = shadow_proxy(mesh).map(|(v, i)| {
            let n = i.len() as u32;
            let vb = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("shadow proxy vertices"),
                contents: bytemuck::cast_slice(&v),
                usage: wgpu::BufferUsages::VERTEX,
            });
            let ib = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("shadow proxy indices"),
                contents: bytemuck::cast_slice(&i),
                usage: wgpu::BufferUsages::INDEX,
            });
            (vb, ib, n)
        });
        let (lo, hi) = mesh.bbox();
        let centre = (lo + hi) * 0.5;
        let radius = mesh.positions.iter().map(|p| (p.as_dvec3() - centre).length()).fold(0.0, f64::max);
        Ok(GpuMesh {
            vertices: d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vertices"),
                contents: bytemuck::cast_slice(&verts),
                usage: wgpu::BufferUsages::VERTEX,
            }),
            indices: d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("indices"),
                contents: bytemuck::cast_slice(&idx),
                usage: wgpu::BufferUsages::INDEX,
            }),
            groups,
            materials,
            sphere: (centre, radius),
            bbox: (lo, hi),
            triangles: mesh.triangles.len(),
            closed: mesh.is_closed(),
            shadow_proxy,
        })
    }
}

/// A large mesh simplified for the shadow pass (meshoptimizer's edge collapse on the
/// welded positions, within [`SHADOW_PROXY_ERROR`] of the diameter); `None` when the
/// mesh is small or does not simplify.
fn shadow_proxy(mesh: &Mesh) -> Option<(Vec<Vertex>, Vec<u32>)> {
    if mesh.triangles.len() <= SHADOW_PROXY_TRIANGLES {
        return None;
    }
    let (positions, ids) = mesh.weld();
    let indices: Vec<u32> = mesh.triangles.iter().flatten().map(|&i| ids[i as usize]).collect();
    let flat: Vec<f32> = positions.iter().flat_map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    let adapter = meshopt::VertexDataAdapter::new(bytemuck::cast_slice(&flat), 12, 0).ok()?;
    let error = (mesh.diameter() * SHADOW_PROXY_ERROR) as f32;
    let opts = meshopt::SimplifyOptions::ErrorAbsolute;
    let out = meshopt::simplify(&indices, &adapter, SHADOW_PROXY_TRIANGLES * 3, error, opts, None);
    if out.is_empty() || out.len() * 10 > indices.len() * 9 {
        return None;
    }
    let vertices =
        positions.iter().map(|p| Vertex { position: p.as_vec3().to_array(), normal: [0.0; 3], uv: [0.0; 2] }).collect();
    Some((vertices, out))
}
