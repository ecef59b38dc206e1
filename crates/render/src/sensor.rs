//! The camera sensor model applied to the rendered radiance: vignetting, exposure,
//! Poisson-Gaussian noise, gain, tone encoding and quantisation. The GPU applies it in the
//! post pass; this module holds its parameters and their meaning.

use photopose_io::Invalid;
use serde::{Deserialize, Serialize};

/// Sensor parameters. Signal chain per pixel and channel:
///
/// 0. optics: thin-lens defocus (when `f_number` > 0), then a Gaussian blur of
///    `blur_sigma` output pixels (0: none), both on the radiance
/// 1. `radiance *= mix(1, cos^4(theta), vignetting)` (theta: the pixel ray's angle to the axis)
/// 2. electrons `e = radiance / exposure * full_well` (radiance `exposure` fills the well)
/// 3. noise (when `noise`): `e += sqrt(e) * N(0,1)` (shot noise, the Gaussian limit of
///    Poisson, good above ~10 e-) `+ read_noise * N(0,1)`
/// 4. `dn = clamp(e / full_well * gain, 0, 1)`, then `dn^(1 / gamma)` (the camera's tone
///    curve), then sRGB-encoded if `srgb`
/// 5. quantised to `bit_depth` (8 or 16) bits; grey sensors use Rec. 709 luminance.
///
/// Noise is a pure function of (`seed`, pixel): the same seed gives the same image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModel {
    /// Radiance that saturates the well at gain 1 (linear units of the renderer).
    pub exposure: f32,
    /// Analogue gain applied after the noise.
    pub gain: f32,
    /// Full-well capacity, electrons.
    pub full_well: f32,
    /// Read noise, electrons RMS.
    pub read_noise: f32,
    /// Natural vignetting strength, 0 (none) to 1 (full cos^4 law).
    pub vignetting: f32,
    /// Optical blur: Gaussian standard deviation in output pixels (0: sharp; at most 16).
    pub blur_sigma: f32,
    /// Thin-lens defocus: the lens's f-number N (0: pinhole, everything sharp). A surface at
    /// camera depth z is spread over its circle of confusion, of diameter
    /// `f^2 / (N (focus_mm - f)) |z - focus_mm| / z` on the sensor (f = fx times the pixel
    /// pitch), up to 32 output pixels; the background counts as infinitely far.
    pub f_number: f32,
    /// Distance in focus, mm along the optical axis (used when `f_number` > 0).
    pub focus_mm: f32,
    /// Pixel pitch, µm: gives the physical focal length fx * pitch (used when `f_number` > 0).
    pub pixel_pitch_um: f32,
    /// Whether to add shot and read noise.
    pub noise: bool,
    /// Output bits per channel: 8 or 16.
    pub bit_depth: u8,
    /// Grey (monochrome) instead of RGB.
    pub grey: bool,
    /// sRGB-encode (as most cameras' 8-bit output is) instead of linear.
    pub srgb: bool,
    /// Tone curve exponent: `dn^(1 / gamma)` before any sRGB encoding (1: none; above 1
    /// lifts the mid-tones, as many cameras' processing does). 0.2 to 5.
    pub gamma: f32,
    /// Noise seed.
    pub seed: u32,
}

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            exposure: 1.0,
            gain: 1.0,
            full_well: 10_000.0,
            read_noise: 5.0,
            vignetting: 0.0,
            blur_sigma: 0.0,
            f_number: 0.0,
            focus_mm: 400.0,
            pixel_pitch_um: 3.45,
            noise: false,
            bit_depth: 8,
            grey: false,
            srgb: true,
            gamma: 1.0,
            seed: 0,
        }
    }
}

impl SensorModel {
    /// An ideal sensor: no noise, no vignetting, 8-bit sRGB.
    pub fn ideal() -> Self {
        Self::default()
    }

    /// Check the parameters (the error names the field, `sensor.<name>`).
    pub fn validate(&self) -> Result<(), Invalid> {
        let bad = |name: &str, message: String| Err(Invalid::new(format!("sensor.{name}"), message));
        for (name, v) in [
            ("exposure", self.exposure),
            ("gain", self.gain),
            ("full_well", self.full_well),
            ("read_noise", self.read_noise),
            ("vignetting", self.vignetting),
            ("blur_sigma", self.blur_sigma),
            ("f_number", self.f_number),
            ("focus_mm", self.focus_mm),
            ("pixel_pitch_um", self.pixel_pitch_um),
            ("gamma", self.gamma),
        ] {
            if !v.is_finite() {
                return bad(name, format!("sensor.{name} = {v} is not a finite number"));
            }
        }
        if !(self.exposure > 0.0) {
            return bad("exposure", format!("sensor.exposure must be positive, got {}", self.exposure));
        }
        for (name, v) in [("gain", self.gain), ("full_well", self.full_well)] {
            if !(v > 0.0) {
                return bad(name, format!("sensor.{name} must be positive, got {v}"));
            }
        }
        if !(self.read_noise >= 0.0) {
            return bad("read_noise", format!("sensor.read_noise must not be negative, got {}", self.read_noise));
        }
        if !(0.0..=1.0).contains(&self.vignetting) {
            return bad("vignetting", format!("sensor.vignetting must be in [0, 1], got {}", self.vignetting));
        }
        if !(0.0..=16.0).contains(&self.blur_sigma) {
            return bad("blur_sigma", format!("sensor.blur_sigma must be in [0, 16] px, got {}", self.blur_sigma));
        }
        if !(self.f_number >= 0.0) {
            return bad(
                "f_number",
                format!("sensor.f_number must be 0 (no defocus) or positive, got {}", self.f_number),
            );
        }
        if self.f_number > 0.0 {
            for (name, v) in [("focus_mm", self.focus_mm), ("pixel_pitch_um", self.pixel_pitch_um)] {
                if !(v > 0.0) {
                    return bad(name, format!("sensor.{name} must be positive with sensor.f_number, got {v}"));
                }
            }
        }
        if !(0.2..=5.0).contains(&self.gamma) {
            return bad("gamma", format!("sensor.gamma must be in [0.2, 5], got {}", self.gamma));
        }
        if self.bit_depth != 8 && self.bit_depth != 16 {
            return bad("bit_depth", format!("sensor.bit_depth must be 8 or 16, got {}", self.bit_depth));
        }
        Ok(())
    }

    /// The largest digital number.
    pub fn max_dn(&self) -> u32 {
        if self.bit_depth == 16 { 65535 } else { 255 }
    }
}
