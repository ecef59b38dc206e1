//! Per-frame uniforms: the projection, lights (and their shadow frusta), the shading
//! passes' view, the post pass's sensor and lens switches, defocus and blur kernels.

use bytemuck::Zeroable;
use glam::{DMat3, DMat4, DQuat, DVec3};

use photopose_io::Invalid;

use super::GpuError;
use super::buffer_types::{FrameU, LightU, MAX_LIGHTS, MAX_POINT_SHADOWS, MAX_SHADOW_MAPS, PassU, PostU, ShadowU};
use super::scene::{Light, RenderOptions, Scene};
use crate::camera::Camera;
use crate::lens::UndistortedView;
use crate::pose::Isometry3;
use crate::sensor::SensorModel;

/// Near and far clip planes, mm. f32 depth keeps ordering well below 0.01 mm at rig
/// distances; the depth *values* come from the camera-z target, not the depth buffer.
pub(super) const NEAR_MM: f64 = 1.0;
pub(super) const FAR_MM: f64 = 1.0e5;

/// The clip-space matrix of a pinhole camera for wgpu (NDC y up, depth 0..1), from OpenCV
/// intrinsics: pixel centre (u, v) maps to framebuffer position (u + 0.5, v + 0.5).
pub fn clip_from_cam(cam: &Camera, near: f64, far: f64) -> DMat4 {
    let (w, h) = (cam.width as f64, cam.height as f64);
    let a = far / (far - near);
    DMat4::from_cols_array(&[
        2.0 * cam.fx / w,
        0.0,
        0.0,
        0.0,
        0.0,
        -2.0 * cam.fy / h,
        0.0,
        0.0,
        2.0 * (cam.cx + 0.5) / w - 1.0,
        1.0 - 2.0 * (cam.cy + 0.5) / h,
        a,
        1.0,
        0.0,
        0.0,
        -a * near,
        0.0,
    ])
}

/// The radius of the sampled blur kernel of parameter `s`: 3 s, less where the taps beyond
/// would weigh under 1e-3 of the centre (small kernels).
fn blur_radius(s: f64) -> i64 {
    let negligible = s * (2.0 * 1000f64.ln()).sqrt();
    ((3.0 * s).ceil() as i64).min((negligible.floor() as i64).max(1))
}

/// The parameter s of the sampled kernel exp(-k^2 / (2 s^2)), |k| <= [`blur_radius`], that
/// blur.wgsl uses, chosen so that the kernel's variance is `sigma`^2 px^2. Sampling the
/// Gaussian at integer pixels with s = sigma loses variance below about 1 px (at sigma 0.4
/// the kernel's variance would be half of sigma^2).
fn discrete_gaussian_parameter(sigma: f32) -> f32 {
    let variance = |s: f64| {
        let r = blur_radius(s);
        let (mut w, mut m2) = (0.0, 0.0);
        for k in -r..=r {
            let g = (-0.5 * (k * k) as f64 / (s * s)).exp();
            w += g;
            m2 += g * (k * k) as f64;
        }
        m2 / w
    };
    let target = sigma as f64 * sigma as f64;
    // The variance rises monotonically with s; bisect between sigma and sigma + 1.
    let (mut lo, mut hi) = (sigma as f64, sigma as f64 + 1.0);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if variance(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)) as f32
}

/// A light's shadow frustum: the projection from the camera frame into its shadow map, and
/// the lookup's depth bias.
pub(super) type ShadowFrustum = (DMat4, f32);

/// The order the shaders see the lights in: light 0 first (it casts the shadow of
/// `RenderOptions::shadows`), then the others by kind, points, spots, directional lights
/// (the shader has one loop per kind), each kind in the scene's order.
pub(super) fn shading_order<'s>(scene: &'s Scene) -> Vec<&'s Light> {
    let kind = |l: &Light| match l {
        Light::Point { .. } => 0,
        Light::Spot { .. } => 1,
        Light::Directional { .. } => 2,
    };
    let mut order: Vec<&Light> = scene.lights.iter().skip(1).collect();
    order.sort_by_key(|l| kind(l));
    scene.lights.first().into_iter().chain(order).collect()
}

/// The shadow frusta of a frame, one per shadow-map layer: light 0's with `shadows` (or
/// with `point_shadows` when it is a point light), and with `point_shadows` one for each
/// point light after it (lights 1.. of [`shading_order`]). `None` where a light casts none
/// (or sits inside the scene), each `opts.shadow_map_size` px. Refuses more point lights
/// than the map array holds.
pub(super) fn shadow_frusta(
    scene: &Scene,
    order: &[&Light],
    opts: &RenderOptions,
) -> Result<Vec<Option<ShadowFrustum>>, Invalid> {
    let shadow_size = opts.shadow_map_size;
    let first_casts = |l: &&&Light| opts.shadows || (opts.point_shadows && matches!(l, Light::Point { .. }));
    let mut out = vec![order.first().filter(first_casts).and_then(|l| shadow_projection(scene, l, shadow_size))];
    if opts.point_shadows {
        let points: Vec<&&Light> = order.iter().skip(1).take_while(|l| matches!(l, Light::Point { .. })).collect();
        if points.len() > MAX_POINT_SHADOWS {
            let message = format!(
                "point_shadows with {} point lights after light 0: at most {} (MAX_SHADOW_MAPS)",
                points.len(),
                MAX_POINT_SHADOWS
            );
            return Err(Invalid::new("point_shadows", message));
        }
        out.extend(points.into_iter().map(|l| shadow_projection(scene, l, shadow_size)));
    }
    Ok(out)
}

/// The projection from the camera frame into `light`'s shadow map, and the depth bias.
fn shadow_projection(scene: &Scene, light: &Light, shadow_size: u32) -> Option<ShadowFrustum> {
    let mut centre = DVec3::ZERO;
    let mut spheres = Vec::new();
    for o in &scene.objects {
        let c = (scene.cam_from_world * o.world_from_model).transform_point(o.mesh.sphere.0);
        spheres.push((c, o.mesh.sphere.1));
        centre += c;
    }
    if spheres.is_empty() {
        return None;
    }
    centre /= spheres.len() as f64;
    let radius = spheres.iter().map(|(c, r)| (*c - centre).length() + r).fold(0.0, f64::max).max(1e-3);
    let eye = match light {
        Light::Point { position, .. } | Light::Spot { position, .. } => scene.cam_from_world.transform_point(*position),
        Light::Directional { direction, .. } => {
            centre - scene.cam_from_world.transform_vector(*direction).normalize() * radius * 20.0
        }
    };
    let to = centre - eye;
    let dist = to.length();
    if dist <= radius * 1.01 {
        return None; // the light sits inside the scene: no single frustum covers it
    }
    let z = to / dist;
    let hint = if z.y.abs() < 0.9 { DVec3::Y } else { DVec3::X };
    let x = hint.cross(z).normalize();
    let y = z.cross(x);
    let cam_from_light = Isometry3::new(DQuat::from_mat3(&DMat3::from_cols(x, y, z)), eye);
    let half = (radius / dist).asin() * 1.05;
    let size = shadow_size as f64;
    let f = 0.5 * size / half.tan();
    let light_cam = Camera::pinhole(shadow_size, shadow_size, f, f, size / 2.0 - 0.5, size / 2.0 - 0.5).ok()?;
    let (near, far) = ((dist - radius * 1.1).max(0.1), dist + radius * 1.1);
    let m = clip_from_cam(&light_cam, near, far) * cam_from_light.inverse().to_mat4();
    // Bias of about one shadow-map texel in depth at the scene centre, in NDC units.
    let texel_mm = dist / f;
    let a = far / (far - near);
    let bias = (a * near / (dist * dist) * texel_mm * 1.5) as f32;
    Some((m, bias))
}

/// The frame uniforms: the view's projection, the shadow frusta of [`shadow_frusta`] (one
/// per layer) and the lights in the camera frame, in [`shading_order`].
pub(super) fn frame_uniform(
    scene: &Scene,
    order: &[&Light],
    view: &Camera,
    shadows: &[Option<ShadowFrustum>],
    shadow_size: u32,
) -> FrameU {
    let points = order.iter().skip(1).filter(|l| matches!(l, Light::Point { .. })).count() as u32;
    let spots = order.iter().skip(1).filter(|l| matches!(l, Light::Spot { .. })).count() as u32;
    let mut lights = [LightU::zeroed(); MAX_LIGHTS];
    for (dst, l) in lights.iter_mut().zip(order.iter().copied()) {
        *dst = light_uniform(&scene.cam_from_world, l);
    }
    let mut maps = [ShadowU::zeroed(); MAX_SHADOW_MAPS];
    for (dst, s) in maps.iter_mut().zip(shadows) {
        *dst = ShadowU {
            clip_from_cam: s.map_or(DMat4::IDENTITY, |s| s.0).as_mat4().to_cols_array_2d(),
            bias: s.map_or(0.0, |s| s.1),
            on: s.is_some() as u32,
            _pad: [0; 2],
        };
    }
    FrameU {
        clip_from_cam: clip_from_cam(view, NEAR_MM, FAR_MM).as_mat4().to_cols_array_2d(),
        shadows: maps,
        ambient: [scene.ambient[0], scene.ambient[1], scene.ambient[2], 0.0],
        light_count: scene.lights.len() as u32,
        shadowed_end: shadows.len().max(1) as u32,
        points_end: 1 + points,
        spots_end: 1 + points + spots,
        shadow_texel: 1.0 / shadow_size as f32,
        _pad: [0.0; 3],
        lights,
    }
}

/// The shading passes' view intrinsics and size; `half_rate`: one shading per 2 x 2 block.
pub(super) fn pass_uniform(view: &Camera, half_rate: bool) -> PassU {
    PassU {
        intr: [view.fx as f32, view.fy as f32, view.cx as f32, view.cy as f32],
        view_size: [view.width, view.height],
        rate: 1 + half_rate as u32,
        _pad: 0,
    }
}

/// The post pass's uniforms: output and view sizes, the view's intrinsics, the sensor.
pub(super) fn post_uniform(scene: &Scene, opts: &RenderOptions, view: &UndistortedView) -> PostU {
    let s = &opts.sensor;
    let view_cam = &view.camera;
    // A pinhole's view is aligned (output u is view k u + k, or u itself): no table.
    let pinhole_offset = if view.supersample > 1.0 { view.supersample as f32 } else { 0.0 };
    let blur = blur_kernel(s.blur_sigma);
    PostU {
        output_size: [scene.camera.width, scene.camera.height],
        view_size: [view_cam.width, view_cam.height],
        view_intrinsics: [view_cam.fx as f32, view_cam.fy as f32, view_cam.cx as f32, view_cam.cy as f32],
        exposure: s.exposure,
        gain: s.gain,
        full_well: s.full_well,
        read_noise: s.read_noise,
        vignetting: s.vignetting,
        view_per_output: view.supersample as f32,
        pinhole_offset,
        seed: s.seed,
        max_dn: s.max_dn(),
        blur_s: blur[0],
        blur_radius: blur[1],
        gamma: s.gamma,
    }
}

/// The optical blur's sampled Gaussian (blur.wgsl along x, the post pass along y):
/// parameter s and radius (see [`discrete_gaussian_parameter`]); zeros for no blur.
pub(super) fn blur_kernel(sigma: f32) -> [f32; 4] {
    if sigma > 0.0 {
        let k = discrete_gaussian_parameter(sigma);
        [k, blur_radius(k as f64) as f32, 0.0, 0.0]
    } else {
        [0.0; 4]
    }
}

/// The focal length in mm: fx times the pixel pitch.
fn focal_mm(camera: &Camera, s: &SensorModel) -> f32 {
    (camera.fx * s.pixel_pitch_um as f64 * 1e-3) as f32
}

/// Refuse a defocusing sensor focused no farther than its focal length (fx times the
/// pixel pitch).
pub(super) fn check_focus(camera: &Camera, s: &SensorModel) -> Result<(), GpuError> {
    let f_mm = focal_mm(camera, s);
    if s.f_number > 0.0 && s.focus_mm <= f_mm * 1.01 {
        let message = format!(
            "sensor.focus_mm {} must be beyond the focal length ({f_mm:.2} mm = fx times the pixel pitch)",
            s.focus_mm
        );
        return Err(Invalid::new("sensor.focus_mm", message).into());
    }
    Ok(())
}

/// The defocus pass's uniforms: the circle of confusion (diameter, sensor plane) of depth
/// z is A f / (S - f) |z - S| / z with aperture A = f / N; here in radiance pixels
/// (`px_per_output` of them per output pixel), halved for the radius; then the focused
/// distance and the largest radius.
pub(super) fn defocus_uniform(camera: &Camera, s: &SensorModel, px_per_output: f32) -> [f32; 4] {
    let f_mm = focal_mm(camera, s);
    let k = 0.5 * f_mm * f_mm / (s.f_number * (s.focus_mm - f_mm)) / (s.pixel_pitch_um * 1e-3) * px_per_output;
    [k, s.focus_mm, 16.0 * px_per_output, 0.0]
}

/// A light in the camera frame, as the shaders read it.
fn light_uniform(cam_from_world: &Isometry3, l: &Light) -> LightU {
    let cw = cam_from_world;
    let f4 = |v: DVec3, w: f32| {
        let v = v.as_vec3();
        [v.x, v.y, v.z, w]
    };
    let not_a_spot = LightU { cos_outer: -2.0, ..LightU::zeroed() };
    match *l {
        Light::Point { position, intensity } => LightU {
            position: f4(cw.transform_point(position), 1.0),
            color: [intensity[0], intensity[1], intensity[2], 0.0],
            ..not_a_spot
        },
        Light::Spot { position, direction, inner_deg, outer_deg, intensity } => LightU {
            position: f4(cw.transform_point(position), 1.0),
            color: [intensity[0], intensity[1], intensity[2], 0.0],
            spot_axis: cw.transform_vector(direction).normalize().as_vec3().to_array(),
            cos_outer: outer_deg.to_radians().cos() as f32,
            cos_inner: inner_deg.to_radians().cos() as f32,
            _pad: [0.0; 3],
        },
        Light::Directional { direction, irradiance } => LightU {
            position: f4(-cw.transform_vector(direction).normalize(), 0.0),
            color: [irradiance[0], irradiance[1], irradiance[2], 0.0],
            ..not_a_spot
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec4;

    #[test]
    fn the_sampled_blur_kernel_has_the_asked_variance() {
        for sigma in [0.2f32, 0.4, 0.7, 1.0, 4.0, 16.0] {
            let s = discrete_gaussian_parameter(sigma) as f64;
            let r = blur_radius(s);
            let w: Vec<f64> = (-r..=r).map(|k| (-0.5 * (k * k) as f64 / (s * s)).exp()).collect();
            let var = (-r..=r).zip(&w).map(|(k, g)| g * (k * k) as f64).sum::<f64>() / w.iter().sum::<f64>();
            let want = (sigma * sigma) as f64;
            assert!((var - want).abs() < 1e-4 * want, "sigma {sigma}: s {s}, variance {var}");
            assert!(s >= sigma as f64 - 1e-6, "sigma {sigma}: s {s}");
        }
    }

    #[test]
    fn projection_matches_camera_project() {
        let cam = Camera::pinhole(640, 480, 700.0, 720.0, 301.3, 255.8).unwrap();
        let m = clip_from_cam(&cam, 1.0, 1e5);
        for p in [DVec3::new(10.0, -20.0, 300.0), DVec3::new(-55.0, 31.0, 800.0)] {
            let c = m * DVec4::new(p.x, p.y, p.z, 1.0);
            let ndc = c.truncate() / c.w;
            // Framebuffer position of a pixel centre u is u + 0.5.
            let fb_x = (ndc.x + 1.0) * 0.5 * cam.width as f64 - 0.5;
            let fb_y = (1.0 - ndc.y) * 0.5 * cam.height as f64 - 0.5;
            let px = cam.project(p).unwrap();
            assert!((fb_x - px.x).abs() < 1e-9 && (fb_y - px.y).abs() < 1e-9);
            assert!(ndc.z > 0.0 && ndc.z < 1.0);
        }
    }
}
