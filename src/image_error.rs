//! Image error metrics for comparing an approximate render to the exact one.
//!
//! Two metrics are provided:
//!
//! * [`rmse`]: root-mean-square error over all channels of the values it is
//!   given (no colour conversion; pass linear values to measure radiometric
//!   error, or sRGB-encoded values to measure display error).
//! * [`flip`]: LDR-ꟻLIP (Andersson et al., "FLIP: A Difference Evaluator for
//!   Alternating Images", HPG 2020), written after the NVIDIA reference
//!   implementation (github.com/NVlabs/flip, `FLIP.h`, separable-filter
//!   version). Its inputs are **linear RGB**; values are clamped to `[0, 1]`,
//!   which is how the reference treats an LDR image it is handed in linear
//!   RGB (it clamps and encodes to sRGB, then its pipeline decodes sRGB back
//!   to linear; that round trip is the identity, so it is skipped here).
//!
//! [`load_linear`] reads a PNG (sRGB-encoded, 8 or 16 bit) or an OpenEXR
//! (linear) file into a linear RGB buffer so that tools can compare files.
//!
//! Buffers are row-major, `width * height` pixels, `[r, g, b]` each.

use std::path::Path;

use rayon::prelude::*;

/// Root-mean-square error over all channels of all pixels, on the values given.
///
/// Returns 0 for empty input. Panics if the buffers differ in length.
pub fn rmse(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    assert_eq!(a.len(), b.len(), "rmse: buffers differ in length");
    if a.is_empty() {
        return 0.0;
    }
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| {
            (0..3)
                .map(|c| {
                    let d = p[c] as f64 - q[c] as f64;
                    d * d
                })
                .sum::<f64>()
        })
        .sum();
    (sum / (3 * a.len()) as f64).sqrt()
}

/// sRGB transfer function, encoded `[0,1]` -> linear (IEC 61966-2-1, as ꟻLIP uses it).
pub fn srgb_to_linear(s: f32) -> f32 {
    if s <= 0.04045 {
        s / 12.92
    } else {
        ((s + 0.055) / 1.055).powf(2.4)
    }
}

/// Inverse sRGB transfer function, linear -> encoded.
pub fn linear_to_srgb(l: f32) -> f32 {
    if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// Pixels per degree of visual angle for an observer `distance` metres from a
/// monitor `monitor_width` metres wide showing `resolution_x` pixels across,
/// with the reference implementation's formula
/// `distance * (resolution_x / monitor_width) * pi / 180`.
pub fn pixels_per_degree(distance: f32, resolution_x: f32, monitor_width: f32) -> f32 {
    distance * (resolution_x / monitor_width) * (std::f32::consts::PI / 180.0)
}

/// ꟻLIP's default viewing condition: 0.7 m from a 0.7 m wide monitor with
/// 3840 pixels across, i.e. `3840 * pi / 180` = 67.0206... pixels per degree.
pub const DEFAULT_PPD: f32 = 3840.0 * std::f32::consts::PI / 180.0;

/// Result of [`flip`].
#[derive(Clone, Debug)]
pub struct FlipResult {
    /// Mean of `map`.
    pub mean: f64,
    /// Per-pixel ꟻLIP error in `[0, 1]`, row-major, `width * height` values.
    pub map: Vec<f32>,
}

// ---------------------------------------------------------------------------
// Reference constants (FLIP.h: FLIPConstants, GaussianConstants).

/// Colour-difference exponent.
const QC: f32 = 0.7;
/// Feature-difference exponent.
const QF: f32 = 0.5;
/// Fraction of cmax below which errors are compressed into `[0, PT]`.
const PC: f32 = 0.4;
/// Error level at `PC * cmax`.
const PT: f32 = 0.95;
/// Peak-to-trough width (degrees) of the human edge detector; stdev = 0.5 w ppd.
const W: f32 = 0.082;

/// Contrast sensitivity functions as sums of two Gaussians in the
/// "alternative form" `a sqrt(pi/b) exp(-pi^2 x^2 / b)`, one per opponent
/// channel (achromatic, red-green, blue-yellow).
const CSF_A1: [f32; 3] = [1.0, 1.0, 34.1];
const CSF_B1: [f32; 3] = [0.0047, 0.0053, 0.04];
const CSF_A2: [f32; 3] = [0.0, 0.0, 13.5];
const CSF_B2: [f32; 3] = [1.0e-5, 1.0e-5, 0.025];

/// D65 reference white and its inverse, as in the reference.
const ILLUMINANT: [f32; 3] = [0.950_428_55, 1.0, 1.088_900_4];
const INV_ILLUMINANT: [f32; 3] = [1.052_156_9, 1.0, 0.918_357_7];

const PI: f32 = std::f32::consts::PI;

fn linear_rgb_to_xyz(c: [f32; 3]) -> [f32; 3] {
    let a11 = 10135552.0 / 24577794.0;
    let a12 = 8788810.0 / 24577794.0;
    let a13 = 4435075.0 / 24577794.0;
    let a21 = 2613072.0 / 12288897.0;
    let a22 = 8788810.0 / 12288897.0;
    let a23 = 887015.0 / 12288897.0;
    let a31 = 1425312.0 / 73733382.0;
    let a32 = 8788810.0 / 73733382.0;
    let a33 = 70074185.0 / 73733382.0;
    [
        a11 * c[0] + a12 * c[1] + a13 * c[2],
        a21 * c[0] + a22 * c[1] + a23 * c[2],
        a31 * c[0] + a32 * c[1] + a33 * c[2],
    ]
}

fn xyz_to_linear_rgb(c: [f32; 3]) -> [f32; 3] {
    [
        3.241_003_3 * c[0] - 1.537_398_9 * c[1] - 0.498_615_87 * c[2],
        -0.969_224_3 * c[0] + 1.875_930_1 * c[1] + 0.041_554_224 * c[2],
        0.055_639_423 * c[0] - 0.204_011_2 * c[1] + 1.057_148_9 * c[2],
    ]
}

fn xyz_to_ycxcz(c: [f32; 3]) -> [f32; 3] {
    let x = c[0] * INV_ILLUMINANT[0];
    let y = c[1] * INV_ILLUMINANT[1];
    let z = c[2] * INV_ILLUMINANT[2];
    [116.0 * y - 16.0, 500.0 * (x - y), 200.0 * (y - z)]
}

fn ycxcz_to_xyz(c: [f32; 3]) -> [f32; 3] {
    let y = (c[0] + 16.0) / 116.0;
    let x = y + c[1] / 500.0;
    let z = y - c[2] / 200.0;
    [x * ILLUMINANT[0], y * ILLUMINANT[1], z * ILLUMINANT[2]]
}

fn xyz_to_lab(c: [f32; 3]) -> [f32; 3] {
    let delta = 6.0f32 / 29.0;
    let delta_cube = delta * delta * delta;
    let factor = 1.0 / (3.0 * delta * delta);
    let term = 4.0 / 29.0;
    let f = |v: f32| {
        if v > delta_cube {
            v.powf(1.0 / 3.0)
        } else {
            factor * v + term
        }
    };
    let x = f(c[0] * INV_ILLUMINANT[0]);
    let y = f(c[1] * INV_ILLUMINANT[1]);
    let z = f(c[2] * INV_ILLUMINANT[2]);
    [116.0 * y - 16.0, 500.0 * (x - y), 200.0 * (y - z)]
}

/// Hunt adjustment: chroma scaled by 0.01 L.
fn hunt(lab: [f32; 3]) -> [f32; 3] {
    [lab[0], 0.01 * lab[0] * lab[1], 0.01 * lab[0] * lab[2]]
}

/// HyAB distance: city-block in L, Euclidean in (a, b).
fn hyab(p: [f32; 3], q: [f32; 3]) -> f32 {
    let dl = (p[0] - q[0]).abs();
    let da = p[1] - q[1];
    let db = p[2] - q[2];
    dl + (da * da + db * db).sqrt()
}

/// `cmax`: HyAB distance between Hunt-adjusted pure green and pure blue,
/// raised to `QC` (the largest difference in the linear RGB cube).
fn cmax() -> f32 {
    let green = hunt(xyz_to_lab(linear_rgb_to_xyz([0.0, 1.0, 0.0])));
    let blue = hunt(xyz_to_lab(linear_rgb_to_xyz([0.0, 0.0, 1.0])));
    hyab(green, blue).powf(QC)
}

/// Maps an exponentiated HyAB difference to `[0, 1]`: `[0, pc cmax)` goes
/// linearly to `[0, pt)`, `[pc cmax, cmax]` to `[pt, 1]`.
fn redistribute(power_delta: f32, cmax: f32) -> f32 {
    let pccmax = PC * cmax;
    if power_delta < pccmax {
        power_delta * (PT / pccmax)
    } else {
        PT + ((power_delta - pccmax) / (cmax - pccmax)) * (1.0 - PT)
    }
}

fn gaussian_alt(x2: f32, a: f32, b: f32) -> f32 {
    a * (PI / b).sqrt() * (-PI * PI * x2 / b).exp()
}

/// Square root of the 2D Gaussian's amplitude, so that the 2D filter
/// `G(x) G(y)` of this 1D filter equals the 2D alternative-form Gaussian.
fn gaussian_alt_sqrt(x2: f32, a: f32, b: f32) -> f32 {
    (a * (PI / b).sqrt()).sqrt() * (-PI * PI * x2 / b).exp()
}

/// Radius of the spatial CSF filters: three standard deviations of the widest
/// Gaussian over all channels.
fn spatial_filter_radius(ppd: f32) -> usize {
    let max_b = CSF_B1
        .iter()
        .chain(CSF_B2.iter())
        .fold(0.0f32, |m, &b| m.max(b));
    (3.0 * (max_b / (2.0 * PI * PI)).sqrt() * ppd).ceil() as usize
}

/// Separable CSF filters. Y and Cx use one normalised Gaussian each; Cz's
/// filter is a sum of two Gaussians, so it is split into two separable
/// components `cz[0]`, `cz[1]` whose 2D outer products sum to a filter with
/// unit sum (FLIP's separatedConvolutions.pdf).
struct SpatialFilters {
    y: Vec<f32>,
    cx: Vec<f32>,
    cz: [Vec<f32>; 2],
}

fn spatial_filters(ppd: f32) -> SpatialFilters {
    let r = spatial_filter_radius(ppd) as i64;
    let dx = 1.0 / ppd;
    let mut f = SpatialFilters {
        y: Vec::new(),
        cx: Vec::new(),
        cz: [Vec::new(), Vec::new()],
    };
    for i in -r..=r {
        let x = i as f32 * dx;
        let x2 = x * x;
        f.y.push(gaussian_alt(x2, CSF_A1[0], CSF_B1[0]));
        f.cx.push(gaussian_alt(x2, CSF_A1[1], CSF_B1[1]));
        f.cz[0].push(gaussian_alt_sqrt(x2, CSF_A1[2], CSF_B1[2]));
        f.cz[1].push(gaussian_alt_sqrt(x2, CSF_A2[2], CSF_B2[2]));
    }
    let sy: f32 = f.y.iter().sum();
    let scx: f32 = f.cx.iter().sum();
    let s0: f32 = f.cz[0].iter().sum();
    let s1: f32 = f.cz[1].iter().sum();
    let scz = (s0 * s0 + s1 * s1).sqrt();
    f.y.iter_mut().for_each(|v| *v /= sy);
    f.cx.iter_mut().for_each(|v| *v /= scx);
    f.cz.iter_mut()
        .for_each(|k| k.iter_mut().for_each(|v| *v /= scz));
    f
}

/// Separable feature filters: normalised Gaussian (`g`, sums to 1), its first
/// derivative (`dg`) and second derivative (`ddg`), the derivatives with
/// positive weights summing to 1 and negative weights to -1.
struct FeatureFilter {
    g: Vec<f32>,
    dg: Vec<f32>,
    ddg: Vec<f32>,
}

fn feature_filter(ppd: f32) -> FeatureFilter {
    let sd = 0.5 * W * ppd;
    let r = (3.0 * sd).ceil() as i64;
    let mut f = FeatureFilter {
        g: Vec::new(),
        dg: Vec::new(),
        ddg: Vec::new(),
    };
    for i in -r..=r {
        let x = i as f32;
        let g = (-(x * x) / (2.0 * sd * sd)).exp();
        f.g.push(g);
        f.dg.push(-x * g);
        f.ddg.push((x * x / (sd * sd) - 1.0) * g);
    }
    let gsum: f32 = f.g.iter().sum();
    f.g.iter_mut().for_each(|v| *v /= gsum);
    for k in [&mut f.dg, &mut f.ddg] {
        let pos: f32 = k.iter().filter(|v| **v > 0.0).sum();
        let neg: f32 = -k.iter().filter(|v| **v < 0.0).sum::<f32>();
        for v in k.iter_mut() {
            *v /= if *v > 0.0 { pos } else { neg };
        }
    }
    f
}

/// Convolves the rows of a `w`-wide image of `N`-component pixels, clamping
/// at the borders (replicated edge pixels, as the reference does): output
/// component `k` is input component `src_comp[k]` filtered with `taps[k]`
/// (all kernels have the same odd length).
fn convolve_x<const N: usize, const M: usize>(
    src: &[[f32; N]],
    w: usize,
    taps: [&[f32]; M],
    src_comp: [usize; M],
) -> Vec<[f32; M]> {
    let r = taps[0].len() / 2;
    let mut out = vec![[0.0f32; M]; src.len()];
    out.par_chunks_mut(w)
        .zip(src.par_chunks(w))
        .for_each(|(orow, srow)| {
            for (x, o) in orow.iter_mut().enumerate() {
                let mut acc = [0.0f32; M];
                for (t, _) in taps[0].iter().enumerate() {
                    let xx = (x + t).saturating_sub(r).min(w - 1);
                    let s = &srow[xx];
                    for k in 0..M {
                        acc[k] += taps[k][t] * s[src_comp[k]];
                    }
                }
                *o = acc;
            }
        });
    out
}

/// Column pass matching [`convolve_x`].
fn convolve_y<const N: usize, const M: usize>(
    src: &[[f32; N]],
    w: usize,
    h: usize,
    taps: [&[f32]; M],
    src_comp: [usize; M],
) -> Vec<[f32; M]> {
    let r = taps[0].len() / 2;
    let mut out = vec![[0.0f32; M]; src.len()];
    out.par_chunks_mut(w).enumerate().for_each(|(y, orow)| {
        for (x, o) in orow.iter_mut().enumerate() {
            let mut acc = [0.0f32; M];
            for (t, _) in taps[0].iter().enumerate() {
                let yy = (y + t).saturating_sub(r).min(h - 1);
                let s = &src[yy * w + x];
                for k in 0..M {
                    acc[k] += taps[k][t] * s[src_comp[k]];
                }
            }
            *o = acc;
        }
    });
    out
}

/// Linear RGB (clamped to `[0,1]`) -> YCxCz.
fn to_ycxcz(img: &[[f32; 3]]) -> Vec<[f32; 3]> {
    img.par_iter()
        .map(|p| {
            let c = [
                p[0].clamp(0.0, 1.0),
                p[1].clamp(0.0, 1.0),
                p[2].clamp(0.0, 1.0),
            ];
            // NaN survives clamp; treat it as black so the map stays finite.
            let c = c.map(|v| if v.is_nan() { 0.0 } else { v });
            xyz_to_ycxcz(linear_rgb_to_xyz(c))
        })
        .collect()
}

/// Spatially filtered image in Hunt-adjusted L*a*b*, via a linear-RGB clamp.
fn csf_filtered_lab(ycxcz: &[[f32; 3]], w: usize, h: usize, f: &SpatialFilters) -> Vec<[f32; 3]> {
    // Components: Y, Cx, Cz (first Gaussian), Cz (second Gaussian).
    let taps = [&f.y[..], &f.cx[..], &f.cz[0][..], &f.cz[1][..]];
    let tmp = convolve_x(ycxcz, w, taps, [0, 1, 2, 2]);
    let filt = convolve_y(&tmp, w, h, taps, [0, 1, 2, 3]);
    filt.par_iter()
        .map(|p| {
            let rgb = xyz_to_linear_rgb(ycxcz_to_xyz([p[0], p[1], p[2] + p[3]]));
            let rgb = rgb.map(|v| v.clamp(0.0, 1.0));
            hunt(xyz_to_lab(linear_rgb_to_xyz(rgb)))
        })
        .collect()
}

/// Edge and point magnitudes of the achromatic channel, normalised to [0,1]
/// as `(Y + 16) / 116`: `[|grad|, |second derivatives|]`.
fn features(ycxcz: &[[f32; 3]], w: usize, h: usize, f: &FeatureFilter) -> Vec<[f32; 2]> {
    let gray: Vec<[f32; 1]> = ycxcz
        .iter()
        .map(|p| [p[0] * (1.0 / 116.0) + 16.0 / 116.0])
        .collect();
    // x pass: dx, ddx, g.
    let tmp = convolve_x(&gray, w, [&f.dg[..], &f.ddg[..], &f.g[..]], [0, 0, 0]);
    // y pass: g * dx, g * ddx, dg * g, ddg * g.
    let taps = [&f.g[..], &f.g[..], &f.dg[..], &f.ddg[..]];
    let d = convolve_y(&tmp, w, h, taps, [0, 1, 2, 2]);
    d.iter()
        .map(|v| {
            let (dx, ddx, dy, ddy) = (v[0], v[1], v[2], v[3]);
            [(dx * dx + dy * dy).sqrt(), (ddx * ddx + ddy * ddy).sqrt()]
        })
        .collect()
}

/// LDR-ꟻLIP between a `reference` and a `test` image, both **linear RGB**
/// (values are clamped to `[0, 1]`; NaN counts as 0), `width * height` pixels,
/// seen at `ppd` pixels per degree ([`DEFAULT_PPD`] for the reference's
/// default viewing condition).
///
/// Pipeline, as in the reference implementation:
/// 1. linear RGB -> XYZ -> YCxCz (opponent space);
/// 2. spatial CSF filtering per channel with separable sums of Gaussians
///    (replicated borders), back to linear RGB and clamped to the unit cube;
/// 3. L*a*b*, Hunt adjustment, HyAB distance, raised to `qc = 0.7` and
///    remapped to `[0,1]` with `pc = 0.4`, `pt = 0.95` and `cmax` (the
///    distance between Hunt-adjusted green and blue): `deltaE_c`;
/// 4. edge (1st derivative of Gaussian) and point (2nd derivative) detection
///    on the normalised achromatic channel of the unfiltered images, stdev
///    `0.5 * 0.082 * ppd` pixels; `deltaE_f = (max(|edge diff|, |point diff|)
///    / sqrt 2)^qf` with `qf = 0.5`;
/// 5. per-pixel error `deltaE_c ^ (1 - deltaE_f)`.
///
/// Panics if a buffer's length is not `width * height`. Empty images give
/// mean 0 and an empty map.
pub fn flip(
    reference: &[[f32; 3]],
    test: &[[f32; 3]],
    width: usize,
    height: usize,
    ppd: f32,
) -> FlipResult {
    let n = width * height;
    assert_eq!(reference.len(), n, "flip: reference is not width*height");
    assert_eq!(test.len(), n, "flip: test is not width*height");
    assert!(ppd > 0.0 && ppd.is_finite(), "flip: ppd must be positive");
    if n == 0 {
        return FlipResult {
            mean: 0.0,
            map: Vec::new(),
        };
    }
    let (w, h) = (width, height);
    let ref_y = to_ycxcz(reference);
    let test_y = to_ycxcz(test);

    // Colour pipeline.
    let sf = spatial_filters(ppd);
    let ref_lab = csf_filtered_lab(&ref_y, w, h, &sf);
    let test_lab = csf_filtered_lab(&test_y, w, h, &sf);
    let cmax = cmax();

    // Feature pipeline.
    let ff = feature_filter(ppd);
    let ref_f = features(&ref_y, w, h, &ff);
    let test_f = features(&test_y, w, h, &ff);

    let norm = 1.0 / 2.0f32.sqrt();
    let map: Vec<f32> = (0..n)
        .into_par_iter()
        .map(|i| {
            let dc = redistribute(hyab(ref_lab[i], test_lab[i]).powf(QC), cmax);
            let edge = (ref_f[i][0] - test_f[i][0]).abs();
            let point = (ref_f[i][1] - test_f[i][1]).abs();
            let df = (norm * edge.max(point)).powf(QF);
            dc.powf(1.0 - df)
        })
        .collect();
    let mean = map.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    FlipResult { mean, map }
}

/// Reads an image file into linear RGB: OpenEXR is taken as linear (alpha
/// dropped), every other format the `image` crate reads (PNG here, 8 or 16
/// bit) as sRGB-encoded and decoded with [`srgb_to_linear`]. Returns
/// `(pixels, width, height)`.
pub fn load_linear(path: impl AsRef<Path>) -> Result<(Vec<[f32; 3]>, usize, usize), String> {
    let path = path.as_ref();
    let reader = image::ImageReader::open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .with_guessed_format()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let linear = reader.format() == Some(image::ImageFormat::OpenExr);
    let img = reader
        .decode()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let rgb = img.to_rgb32f();
    let px = rgb
        .pixels()
        .map(|p| if linear { p.0 } else { p.0.map(srgb_to_linear) })
        .collect();
    Ok((px, w, h))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic xorshift noise in [0, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    fn uniform(w: usize, h: usize, c: [f32; 3]) -> Vec<[f32; 3]> {
        vec![c; w * h]
    }

    /// A smooth test scene: gradients, a disc and some colour.
    fn scene(w: usize, h: usize) -> Vec<[f32; 3]> {
        let mut v = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let u = x as f32 / w as f32;
                let t = y as f32 / h as f32;
                let d = ((u - 0.5).powi(2) + (t - 0.5).powi(2)).sqrt();
                let disc = if d < 0.25 { 0.6 } else { 0.0 };
                v.push([0.2 + 0.6 * u, 0.1 + 0.5 * t + disc * 0.5, 0.3 + disc * 0.4]);
            }
        }
        v
    }

    fn noisy(img: &[[f32; 3]], amp: f32, seed: u64) -> Vec<[f32; 3]> {
        let mut r = Rng(seed);
        img.iter()
            .map(|p| p.map(|c| (c + amp * (2.0 * r.next() - 1.0)).clamp(0.0, 1.0)))
            .collect()
    }

    #[test]
    fn rmse_values() {
        let a = vec![[0.0, 0.0, 0.0]; 4];
        let b = vec![[1.0, 1.0, 1.0]; 4];
        assert_eq!(rmse(&a, &a), 0.0);
        assert!((rmse(&a, &b) - 1.0).abs() < 1e-12);
        // One channel of one of two pixels off by 0.6: sqrt(0.36 / 6).
        let c = vec![[0.0, 0.0, 0.0], [0.0, 0.6, 0.0]];
        let d = vec![[0.0; 3]; 2];
        assert!((rmse(&c, &d) - (0.36f64 / 6.0).sqrt()).abs() < 1e-7);
        assert_eq!(rmse(&[], &[]), 0.0);
    }

    #[test]
    fn srgb_round_trip() {
        for i in 0..=100 {
            let v = i as f32 / 100.0;
            assert!((srgb_to_linear(linear_to_srgb(v)) - v).abs() < 1e-5);
        }
        assert!((srgb_to_linear(0.5) - 0.214_041).abs() < 1e-5);
    }

    #[test]
    fn default_ppd() {
        assert!((DEFAULT_PPD - pixels_per_degree(0.7, 3840.0, 0.7)).abs() < 1e-4);
        assert!((DEFAULT_PPD - 67.0206).abs() < 1e-3);
    }

    #[test]
    fn filter_sizes_and_normalisation() {
        // At the default ppd the CSF radius is ceil(3 sqrt(0.04 / 2pi^2) 67.02) = 10
        // and the feature stdev is 0.5 * 0.082 * 67.02 = 2.748, radius 9.
        assert_eq!(spatial_filter_radius(DEFAULT_PPD), 10);
        let sf = spatial_filters(DEFAULT_PPD);
        assert_eq!(sf.y.len(), 21);
        assert!((sf.y.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        assert!((sf.cx.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        let s0: f32 = sf.cz[0].iter().sum();
        let s1: f32 = sf.cz[1].iter().sum();
        assert!((s0 * s0 + s1 * s1 - 1.0).abs() < 1e-5);
        let ff = feature_filter(DEFAULT_PPD);
        assert_eq!(ff.g.len(), 19);
        for k in [&ff.dg, &ff.ddg] {
            let pos: f32 = k.iter().filter(|v| **v > 0.0).sum();
            let neg: f32 = k.iter().filter(|v| **v < 0.0).sum();
            assert!((pos - 1.0).abs() < 1e-5 && (neg + 1.0).abs() < 1e-5);
            assert!(k.iter().sum::<f32>().abs() < 1e-5);
        }
    }

    #[test]
    fn identical_images_give_zero() {
        let (w, h) = (48, 40);
        let img = scene(w, h);
        let r = flip(&img, &img, w, h, DEFAULT_PPD);
        assert_eq!(r.map.len(), w * h);
        assert_eq!(r.mean, 0.0);
        assert!(r.map.iter().all(|&v| v == 0.0));
    }

    /// The value the formula gives for two uniform images: no features, so
    /// the error is the redistributed colour difference alone. Computed here
    /// in f64 independently of the implementation's helpers.
    fn uniform_expected(a: [f64; 3], b: [f64; 3]) -> f64 {
        fn lab(c: [f64; 3]) -> [f64; 3] {
            let m = [
                [
                    10135552.0 / 24577794.0,
                    8788810.0 / 24577794.0,
                    4435075.0 / 24577794.0,
                ],
                [
                    2613072.0 / 12288897.0,
                    8788810.0 / 12288897.0,
                    887015.0 / 12288897.0,
                ],
                [
                    1425312.0 / 73733382.0,
                    8788810.0 / 73733382.0,
                    70074185.0 / 73733382.0,
                ],
            ];
            let inv = [1.052156925, 1.0, 0.918357670];
            let mut t = [0.0; 3];
            for i in 0..3 {
                let v = (m[i][0] * c[0] + m[i][1] * c[1] + m[i][2] * c[2]) * inv[i];
                let d: f64 = 6.0 / 29.0;
                t[i] = if v > d * d * d {
                    v.cbrt()
                } else {
                    v / (3.0 * d * d) + 4.0 / 29.0
                };
            }
            let l = 116.0 * t[1] - 16.0;
            [
                l,
                0.01 * l * 500.0 * (t[0] - t[1]),
                0.01 * l * 200.0 * (t[1] - t[2]),
            ]
        }
        let hy = |p: [f64; 3], q: [f64; 3]| {
            (p[0] - q[0]).abs() + ((p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        };
        let cmax = hy(lab([0.0, 1.0, 0.0]), lab([0.0, 0.0, 1.0])).powf(0.7);
        let e = hy(lab(a), lab(b)).powf(0.7);
        let pccmax = 0.4 * cmax;
        if e < pccmax {
            e * 0.95 / pccmax
        } else {
            0.95 + (e - pccmax) / (cmax - pccmax) * 0.05
        }
    }

    /// Mean ꟻLIP of synthetic 8-bit sRGB images (a gradient, a disc, a
    /// shadow-like darker block, isolated bright pixels; defined by integer
    /// formulas so that any implementation can rebuild them) against the
    /// values the reference implementation gives for the same images as
    /// PNG files: NVIDIA's `flip-evaluator` 1.7 from PyPI, `evaluate(ref,
    /// test, "LDR")` with its default 67.02 pixels per degree (the formulas
    /// and the call are in `docs/measurements.md`). On the renders of
    /// `scenes/grids/bunny-m3.ron` it agreed to 6e-7 as well.
    #[test]
    fn matches_the_reference_implementation() {
        let (w, h) = (160usize, 120usize);
        let img = |kind: u32| -> Vec<[f32; 3]> {
            let mut out = Vec::with_capacity(w * h);
            for y in 0..h as i64 {
                for x in 0..w as i64 {
                    out.push(std::array::from_fn(|c| {
                        let c = c as i64;
                        let mut v = (40 + x * 150 / w as i64 + y * 50 / h as i64 + c * 10).min(255);
                        if (x - 80).pow(2) + (y - 60).pow(2) < 900 {
                            v = 200 - c * 40;
                        }
                        if kind >= 1 && (20..60).contains(&x) && (70..100).contains(&y) {
                            v /= 3;
                        }
                        if kind >= 1 && (x * 31 + y * 17) % 97 == 0 {
                            v = 255;
                        }
                        if kind == 2 && (x + y) % 5 == 0 {
                            v = (v + 1).min(255);
                        }
                        if kind == 3 {
                            v = 255 - v;
                        }
                        srgb_to_linear(v as f32 / 255.0)
                    }));
                }
            }
            out
        };
        for (r, t, want) in [
            (0, 1, 0.09142551571130753),
            (1, 2, 0.010134966112673283),
            (0, 3, 0.7977313995361328),
            (1, 0, 0.09142551571130753),
        ] {
            let got = flip(&img(r), &img(t), w, h, DEFAULT_PPD).mean;
            assert!(
                (got - want).abs() < 1e-5,
                "images {r}, {t}: {got} against the reference's {want}"
            );
        }
    }

    #[test]
    fn black_vs_white_uniform() {
        // Pure black vs pure white (uniform) is not 1: L* differs by 100, so
        // (100^0.7 = 25.12) lies between pc*cmax (16.5) and cmax (41.2), and
        // deltaE_c = 0.95 + 0.05 * (25.12 - 16.48) / (41.2 - 16.48) = 0.9675;
        // uniform images have no features, so the exponent is 1.
        let (w, h) = (32, 24);
        let r = flip(
            &uniform(w, h, [0.0; 3]),
            &uniform(w, h, [1.0; 3]),
            w,
            h,
            DEFAULT_PPD,
        );
        let want = uniform_expected([0.0; 3], [1.0; 3]);
        assert!((want - 0.9675).abs() < 1e-3, "{want}");
        assert!((r.mean - want).abs() < 1e-4, "{} vs {want}", r.mean);
        assert!(r.map.iter().all(|&v| (v as f64 - want).abs() < 1e-4));
        // The largest colour difference, green vs blue, maps to exactly 1.
        let g = flip(
            &uniform(w, h, [0.0, 1.0, 0.0]),
            &uniform(w, h, [0.0, 0.0, 1.0]),
            w,
            h,
            DEFAULT_PPD,
        );
        assert!((g.mean - 1.0).abs() < 1e-4, "{}", g.mean);
        // A small uniform grey shift, below pc*cmax.
        let s = flip(
            &uniform(w, h, [0.2; 3]),
            &uniform(w, h, [0.22; 3]),
            w,
            h,
            DEFAULT_PPD,
        );
        let want = uniform_expected([0.2; 3], [0.22; 3]);
        assert!(
            want < 0.95 && (s.mean - want).abs() < 1e-4,
            "{} {want}",
            s.mean
        );
    }

    #[test]
    fn out_of_range_inputs_are_clamped() {
        let (w, h) = (16, 16);
        let a = flip(
            &uniform(w, h, [-1.0; 3]),
            &uniform(w, h, [5.0; 3]),
            w,
            h,
            30.0,
        );
        let b = flip(
            &uniform(w, h, [0.0; 3]),
            &uniform(w, h, [1.0; 3]),
            w,
            h,
            30.0,
        );
        assert_eq!(a.map, b.map);
        let n = flip(
            &uniform(w, h, [f32::NAN; 3]),
            &uniform(w, h, [0.0; 3]),
            w,
            h,
            30.0,
        );
        assert_eq!(n.mean, 0.0);
    }

    #[test]
    fn error_grows_with_noise_amplitude() {
        let (w, h) = (64, 48);
        let img = scene(w, h);
        let mut last = 0.0;
        for &amp in &[0.01f32, 0.03, 0.1, 0.3] {
            let r = flip(&img, &noisy(&img, amp, 7), w, h, DEFAULT_PPD);
            assert!(r.mean > last, "amp {amp}: {} <= {last}", r.mean);
            assert!(r.map.iter().all(|v| (0.0..=1.0).contains(v)));
            last = r.mean;
        }
        assert!(last > 0.2, "{last}");
    }

    #[test]
    fn single_pixel_difference_is_small_but_nonzero() {
        let (w, h) = (40, 40);
        let img = uniform(w, h, [0.5; 3]);
        let mut t = img.clone();
        t[20 * w + 20] = [0.6, 0.5, 0.5];
        let r = flip(&img, &t, w, h, DEFAULT_PPD);
        assert!(r.mean > 0.0 && r.mean < 0.01, "{}", r.mean);
        // The error is local: largest at the pixel, zero far away.
        let max = r.map.iter().cloned().fold(0.0f32, f32::max);
        assert_eq!(r.map[20 * w + 20], max);
        assert!(max > 0.05 && max < 0.9, "{max}");
        assert_eq!(r.map[0], 0.0);
        // A bigger difference at the same pixel gives a bigger error.
        t[20 * w + 20] = [1.0, 0.2, 0.2];
        let r2 = flip(&img, &t, w, h, DEFAULT_PPD);
        assert!(r2.mean > r.mean);
    }

    #[test]
    fn roughly_symmetric() {
        let (w, h) = (48, 48);
        let a = scene(w, h);
        let b = noisy(&a, 0.1, 3);
        let ab = flip(&a, &b, w, h, DEFAULT_PPD).mean;
        let ba = flip(&b, &a, w, h, DEFAULT_PPD).mean;
        // Colour and feature terms are both symmetric in the reference's
        // formulation (|a - b| throughout), so the means agree to rounding.
        assert!((ab - ba).abs() < 1e-5 * ab.max(1e-3), "{ab} vs {ba}");
    }

    #[test]
    fn edges_raise_the_error_of_a_shifted_step() {
        // A vertical edge vs the same edge moved by one pixel. The spatial
        // filter spreads (and weakens) the colour difference; the feature
        // term raises the error near the edge above the colour term alone.
        let (w, h) = (40, 20);
        let step = |e: usize| -> Vec<[f32; 3]> {
            (0..w * h)
                .map(|i| if i % w < e { [0.1; 3] } else { [0.8; 3] })
                .collect()
        };
        let (a, b) = (step(20), step(21));
        let r = flip(&a, &b, w, h, DEFAULT_PPD);
        let row = &r.map[10 * w..11 * w];
        // The error peaks next to the moved edge and is exactly zero beyond
        // the filters' reach (CSF radius 10 px at this ppd).
        let peak = (0..w).max_by(|&i, &j| row[i].total_cmp(&row[j])).unwrap();
        assert!((18..=21).contains(&peak), "peak at {peak}");
        assert!(row[peak] > 0.4, "{}", row[peak]);
        for (x, v) in row.iter().enumerate() {
            if x.abs_diff(20) > 10 {
                assert_eq!(*v, 0.0, "x {x}");
            }
        }
        // Colour term alone at the peak. (At x = 20 the two edges are equally
        // far, 0.5 px, so the edge magnitudes agree and the feature term is 0:
        // there ꟻLIP equals the colour term exactly.)
        let sf = spatial_filters(DEFAULT_PPD);
        let la = csf_filtered_lab(&to_ycxcz(&a), w, h, &sf);
        let lb = csf_filtered_lab(&to_ycxcz(&b), w, h, &sf);
        let dc = |x: usize| redistribute(hyab(la[10 * w + x], lb[10 * w + x]).powf(QC), cmax());
        assert!(
            row[peak] > dc(peak),
            "flip {} vs colour-only {}",
            row[peak],
            dc(peak)
        );
        assert!((row[20] - dc(20)).abs() < 1e-6, "{} {}", row[20], dc(20));
    }

    /// Direct 2D (non-separable) ꟻLIP written after the reference's first,
    /// Python, formulation (2D kernels, replicated borders), to check the
    /// separable implementation against.
    fn flip_2d(a: &[[f32; 3]], b: &[[f32; 3]], w: usize, h: usize, ppd: f32) -> Vec<f32> {
        let conv = |img: &[f32], k: &[f32], r: i64| -> Vec<f32> {
            let mut out = vec![0.0f32; w * h];
            for y in 0..h as i64 {
                for x in 0..w as i64 {
                    let mut s = 0.0f64;
                    for j in -r..=r {
                        for i in -r..=r {
                            let xx = (x + i).clamp(0, w as i64 - 1) as usize;
                            let yy = (y + j).clamp(0, h as i64 - 1) as usize;
                            let kk = k[((j + r) * (2 * r + 1) + i + r) as usize];
                            s += kk as f64 * img[yy * w + xx] as f64;
                        }
                    }
                    out[y as usize * w + x as usize] = s as f32;
                }
            }
            out
        };
        let r = spatial_filter_radius(ppd) as i64;
        let csf = |c: usize| -> Vec<f32> {
            let mut k = Vec::new();
            for j in -r..=r {
                for i in -r..=r {
                    let z = ((i * i + j * j) as f32) / (ppd * ppd);
                    k.push(
                        gaussian_alt(z, CSF_A1[c], CSF_B1[c])
                            + gaussian_alt(z, CSF_A2[c], CSF_B2[c]),
                    );
                }
            }
            let s: f32 = k.iter().sum();
            k.iter().map(|v| v / s).collect()
        };
        let sd = 0.5 * W * ppd;
        let fr = (3.0 * sd).ceil() as i64;
        let feat = |point: bool, transpose: bool| -> Vec<f32> {
            let mut k = Vec::new();
            for j in -fr..=fr {
                for i in -fr..=fr {
                    let (x, y) = if transpose { (j, i) } else { (i, j) };
                    let g = (-((x * x + y * y) as f32) / (2.0 * sd * sd)).exp();
                    let x = x as f32;
                    k.push(if point {
                        (x * x / (sd * sd) - 1.0) * g
                    } else {
                        -x * g
                    });
                }
            }
            let pos: f32 = k.iter().filter(|v| **v > 0.0).sum();
            let neg: f32 = -k.iter().filter(|v| **v < 0.0).sum::<f32>();
            k.iter()
                .map(|v| if *v > 0.0 { v / pos } else { v / neg })
                .collect()
        };
        let prep = |img: &[[f32; 3]]| {
            let y = to_ycxcz(img);
            let ch: Vec<Vec<f32>> = (0..3)
                .map(|c| conv(&y.iter().map(|p| p[c]).collect::<Vec<_>>(), &csf(c), r))
                .collect();
            let lab: Vec<[f32; 3]> = (0..w * h)
                .map(|i| {
                    let rgb = xyz_to_linear_rgb(ycxcz_to_xyz([ch[0][i], ch[1][i], ch[2][i]]));
                    hunt(xyz_to_lab(linear_rgb_to_xyz(
                        rgb.map(|v| v.clamp(0.0, 1.0)),
                    )))
                })
                .collect();
            let gray: Vec<f32> = y.iter().map(|p| (p[0] + 16.0) / 116.0).collect();
            let mag = |point: bool| -> Vec<f32> {
                let fx = conv(&gray, &feat(point, false), fr);
                let fy = conv(&gray, &feat(point, true), fr);
                fx.iter()
                    .zip(&fy)
                    .map(|(a, b)| (a * a + b * b).sqrt())
                    .collect()
            };
            (lab, mag(false), mag(true))
        };
        let (la, ea, pa) = prep(a);
        let (lb, eb, pb) = prep(b);
        let cmax = cmax();
        (0..w * h)
            .map(|i| {
                let dc = redistribute(hyab(la[i], lb[i]).powf(QC), cmax);
                let df =
                    ((ea[i] - eb[i]).abs().max((pa[i] - pb[i]).abs()) / 2.0f32.sqrt()).powf(QF);
                dc.powf(1.0 - df)
            })
            .collect()
    }

    #[test]
    fn separable_matches_direct_2d() {
        let (w, h) = (30, 26);
        let a = noisy(&scene(w, h), 0.05, 11);
        let b = noisy(&a, 0.2, 5);
        for ppd in [DEFAULT_PPD, 20.0] {
            let sep = flip(&a, &b, w, h, ppd);
            let direct = flip_2d(&a, &b, w, h, ppd);
            let worst = sep
                .map
                .iter()
                .zip(&direct)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 2e-3, "ppd {ppd}: max per-pixel difference {worst}");
            let dmean = direct.iter().map(|&v| v as f64).sum::<f64>() / (w * h) as f64;
            assert!((sep.mean - dmean).abs() < 1e-4, "{} vs {dmean}", sep.mean);
        }
    }

    #[test]
    fn load_linear_png_and_exr() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("a.png");
        let mut img = image::RgbImage::new(3, 2);
        img.put_pixel(0, 0, image::Rgb([255, 128, 0]));
        img.save(&png).unwrap();
        let (px, w, h) = load_linear(&png).unwrap();
        assert_eq!((w, h, px.len()), (3, 2, 6));
        assert!((px[0][0] - 1.0).abs() < 1e-6);
        assert!((px[0][1] - srgb_to_linear(128.0 / 255.0)).abs() < 1e-6);
        assert_eq!(px[0][2], 0.0);

        let exr = dir.path().join("a.exr");
        let mut f = image::Rgb32FImage::new(2, 2);
        f.put_pixel(1, 1, image::Rgb([0.25, 2.5, 0.125]));
        image::DynamicImage::ImageRgb32F(f).save(&exr).unwrap();
        let (px, w, h) = load_linear(&exr).unwrap();
        assert_eq!((w, h), (2, 2));
        assert_eq!(px[3], [0.25, 2.5, 0.125]);

        assert!(load_linear(dir.path().join("missing.png")).is_err());
    }
}
