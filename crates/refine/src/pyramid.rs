//! The photograph at strides 1, 2, 4, ...: level `l` averages blocks of 2^l x 2^l pixels.

use glam::DVec2;

/// One level: RGB as f32 (0..255, the file's encoding), row-major.
#[derive(Debug, Clone)]
pub struct Level {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// RGB triples.
    pub rgb: Vec<[f32; 3]>,
}

impl Level {
    /// Bilinear sample at level coordinates (pixel centres at integers); `None` outside.
    pub fn sample(&self, p: DVec2) -> Option<[f32; 3]> {
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x <= (self.width - 1) as f64 && p.y <= (self.height - 1) as f64) {
            return None;
        }
        let (x0, y0) = (p.x.floor() as usize, p.y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = ((p.x - x0 as f64) as f32, (p.y - y0 as f64) as f32);
        let at = |x: usize, y: usize| self.rgb[y * self.width + x];
        let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
        Some(std::array::from_fn(|k| {
            (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy
        }))
    }
}

/// An image pyramid, with the full-resolution level also in linear light.
#[derive(Debug, Clone)]
pub struct Pyramid {
    levels: Vec<Level>,
    linear: Level,
}

/// sRGB decoding of an 8-bit value to linear light, scaled to 0..255.
fn srgb_to_linear(v: u8) -> f32 {
    let c = f32::from(v) / 255.0;
    255.0 * if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

impl Pyramid {
    /// Build `levels` levels (at least one) from an RGB image; `srgb`: the image is
    /// sRGB-encoded (so the linear level decodes it), else already linear.
    pub fn new(image: &image::RgbImage, levels: usize, srgb: bool) -> Self {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let base = Level { width: w, height: h, rgb: image.pixels().map(|p| p.0.map(f32::from)).collect() };
        let linear = if srgb {
            let lut: Vec<f32> = (0..=255u8).map(srgb_to_linear).collect();
            Level { width: w, height: h, rgb: image.pixels().map(|p| p.0.map(|v| lut[v as usize])).collect() }
        } else {
            base.clone()
        };
        let mut out = vec![base];
        while out.len() < levels.max(1) {
            let prev = out.last().expect("one level");
            if prev.width < 2 || prev.height < 2 {
                break;
            }
            let (nw, nh) = (prev.width.div_ceil(2), prev.height.div_ceil(2));
            let mut rgb = vec![[0.0f32; 3]; nw * nh];
            for y in 0..nh {
                for x in 0..nw {
                    let mut acc = [0.0f32; 3];
                    let mut n = 0.0f32;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (sx, sy) = (2 * x + dx, 2 * y + dy);
                        if sx < prev.width && sy < prev.height {
                            let v = prev.rgb[sy * prev.width + sx];
                            for k in 0..3 {
                                acc[k] += v[k];
                            }
                            n += 1.0;
                        }
                    }
                    rgb[y * nw + x] = acc.map(|a| a / n);
                }
            }
            out.push(Level { width: nw, height: nh, rgb });
        }
        Self { levels: out, linear }
    }

    /// The full-resolution image in linear light (where blur mixes colours in proportion).
    pub fn linear(&self) -> &Level {
        &self.linear
    }

    /// Number of levels.
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    /// Whether there are no levels (never: a pyramid has at least its base).
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// Level `l`, clamped to the coarsest there is.
    pub fn level(&self, l: usize) -> &Level {
        &self.levels[l.min(self.levels.len() - 1)]
    }

    /// Sample at full-resolution pixel `p` from level `l` (stride 2^l).
    pub fn sample(&self, l: usize, p: DVec2) -> Option<[f32; 3]> {
        let l = l.min(self.levels.len() - 1);
        let s = (1usize << l) as f64;
        self.levels[l].sample((p - DVec2::splat((s - 1.0) * 0.5)) / s)
    }
}
