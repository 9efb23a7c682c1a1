//! The scene file as written: serde structures for RON, parsed strictly
//! (unknown fields are errors) and checked for values that cannot render.
//! `format-spec/scene-ron.md` is the normative description.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::Vec3;
use serde::Deserialize;

/// A whole scene file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, rename = "Scene")]
pub struct SceneDesc {
    pub camera: CameraDesc,
    /// Image path, relative to the scene file; `.png` or `.exr`.
    #[serde(default = "default_output")]
    pub output: PathBuf,
    /// Linear RGB where a camera ray hits nothing.
    #[serde(default)]
    pub background: [f32; 3],
    /// Fraction of a material's colour seen without any light.
    #[serde(default = "default_ambient")]
    pub ambient: f32,
    /// Frames of the animation (1: a still).
    #[serde(default = "one")]
    pub frames: u32,
    #[serde(default)]
    pub lights: Vec<LightDesc>,
    #[serde(default, deserialize_with = "unique_keys")]
    pub materials: BTreeMap<String, MaterialDesc>,
    #[serde(deserialize_with = "unique_keys")]
    pub meshes: BTreeMap<String, MeshDesc>,
    pub instances: Vec<InstanceDesc>,
}

/// A map whose repeated keys are an error, not a silent overwrite.
fn unique_keys<'de, D, V>(d: D) -> Result<BTreeMap<String, V>, D::Error>
where
    D: serde::Deserializer<'de>,
    V: Deserialize<'de>,
{
    struct Unique<V>(std::marker::PhantomData<V>);
    impl<'de, V: Deserialize<'de>> serde::de::Visitor<'de> for Unique<V> {
        type Value = BTreeMap<String, V>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a map from names")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(
            self,
            mut m: A,
        ) -> Result<Self::Value, A::Error> {
            let mut out = BTreeMap::new();
            while let Some((k, v)) = m.next_entry::<String, V>()? {
                if out.contains_key(&k) {
                    return Err(serde::de::Error::custom(format!("{k:?} is defined twice")));
                }
                out.insert(k, v);
            }
            Ok(out)
        }
    }
    d.deserialize_map(Unique(std::marker::PhantomData))
}

fn default_output() -> PathBuf {
    PathBuf::from("out.png")
}
fn default_ambient() -> f32 {
    0.1
}
fn one() -> u32 {
    1
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDesc {
    pub eye: [f32; 3],
    pub target: [f32; 3],
    #[serde(default = "default_up")]
    pub up: [f32; 3],
    /// Vertical field of view in degrees.
    #[serde(default = "default_fov")]
    pub fov: f32,
    #[serde(default = "default_width")]
    pub width: u32,
    #[serde(default = "default_height")]
    pub height: u32,
}

fn default_up() -> [f32; 3] {
    [0.0, 1.0, 0.0]
}
fn default_fov() -> f32 {
    45.0
}
fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum LightDesc {
    /// Radiant intensity falls off with the squared distance; nothing is lit
    /// beyond `range`.
    Point {
        position: [f32; 3],
        #[serde(default = "white")]
        color: [f32; 3],
        #[serde(default = "unit")]
        intensity: f32,
        #[serde(default)]
        range: Option<f32>,
    },
    /// Light from infinitely far away, travelling along `direction`.
    Directional {
        direction: [f32; 3],
        #[serde(default = "white")]
        color: [f32; 3],
        #[serde(default = "unit")]
        intensity: f32,
    },
}

fn white() -> [f32; 3] {
    [1.0; 3]
}
fn unit() -> f32 {
    1.0
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialDesc {
    /// Diffuse albedo, linear RGB in [0, 1].
    pub color: [f32; 3],
}

/// A mesh: a source mesh baked (and cached) with `n` and `depth`, or a baked
/// `.lsb` file (then `n` and `depth` must be absent).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshDesc {
    pub path: PathBuf,
    #[serde(default)]
    pub n: Option<u32>,
    #[serde(default)]
    pub depth: Option<u32>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceDesc {
    pub mesh: String,
    #[serde(default)]
    pub material: Option<String>,
    #[serde(default)]
    pub transform: TransformDesc,
    #[serde(default)]
    pub animation: Option<AnimationDesc>,
}

/// Translation, rotation and scale (applied as T·R·S), or a full matrix.
/// Double precision, so a transform written out reads back exactly.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformDesc {
    #[serde(default)]
    pub translation: Option<[f64; 3]>,
    #[serde(default)]
    pub rotation: Option<RotationDesc>,
    #[serde(default)]
    pub scale: Option<ScaleDesc>,
    /// Rows of a 4×4 affine matrix (the last row must be 0 0 0 1); excludes
    /// the three fields above.
    #[serde(default)]
    pub matrix: Option<[[f64; 4]; 4]>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum RotationDesc {
    /// Unit quaternion `(x, y, z, w)` (normalised on load).
    Quat([f64; 4]),
    /// Degrees about x, then y, then z (extrinsic).
    Euler([f64; 3]),
    /// Degrees about an axis.
    AxisAngle { axis: [f64; 3], degrees: f64 },
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(untagged)]
pub enum ScaleDesc {
    Uniform(f64),
    PerAxis([f64; 3]),
}

/// Motion of an instance over the frames, on top of its transform.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum AnimationDesc {
    /// Constant velocities per frame: a rotation about `axis` through the
    /// centre of the instance's bounds (it spins in place), then a translation.
    Velocity {
        #[serde(default)]
        linear: [f64; 3],
        #[serde(default = "default_axis")]
        axis: [f64; 3],
        #[serde(default)]
        degrees: f64,
    },
    /// Transforms at given frames, interpolated linearly (rotations by slerp)
    /// and held constant before the first and after the last key.
    Keyframes(Vec<KeyDesc>),
}

fn default_axis() -> [f64; 3] {
    [0.0, 1.0, 0.0]
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyDesc {
    pub frame: f64,
    #[serde(default)]
    pub translation: Option<[f64; 3]>,
    #[serde(default)]
    pub rotation: Option<RotationDesc>,
    #[serde(default)]
    pub scale: Option<ScaleDesc>,
}

/// A scene file that could not be read, with where and why.
#[derive(Debug, thiserror::Error)]
#[error("{path}{}: {message}", at.map(|(l, c)| format!(":{l}:{c}")).unwrap_or_default())]
pub struct DescError {
    pub path: PathBuf,
    /// Line and column (1-based) where the parser stopped.
    pub at: Option<(usize, usize)>,
    pub message: String,
}

impl SceneDesc {
    /// Parses RON text (`path` only names the file in errors).
    pub fn parse(text: &str, path: &Path) -> Result<SceneDesc, DescError> {
        let opts = ron::Options::default()
            .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
        // Some editors start UTF-8 files with a byte-order mark; RON does not
        // expect one (columns on line 1 count from after it).
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let desc: SceneDesc = opts.from_str(text).map_err(|e| DescError {
            path: path.to_owned(),
            at: Some((e.position.line, e.position.col)),
            message: e.code.to_string(),
        })?;
        desc.check().map_err(|message| DescError {
            path: path.to_owned(),
            at: None,
            message,
        })?;
        Ok(desc)
    }

    /// Values that parse but cannot render.
    fn check(&self) -> Result<(), String> {
        let c = &self.camera;
        finite3("camera.eye", c.eye)?;
        finite3("camera.target", c.target)?;
        finite3("camera.up", c.up)?;
        if c.width == 0 || c.height == 0 || c.width > 1 << 15 || c.height > 1 << 15 {
            return Err(format!(
                "camera resolution {}x{} must be between 1 and 32768 per side",
                c.width, c.height
            ));
        }
        if !(c.fov > 0.0 && c.fov < 180.0) {
            return Err(format!(
                "camera.fov {} must be strictly between 0 and 180 degrees",
                c.fov
            ));
        }
        // In f64: far eyes would overflow these products in f32.
        let view = Vec3::from(c.target).as_dvec3() - Vec3::from(c.eye).as_dvec3();
        let up = Vec3::from(c.up).as_dvec3();
        if !(view.length() > 0.0) {
            return Err("camera.eye and camera.target coincide".into());
        }
        // Camera rays are made in f32, which squares this distance.
        if !(view.length() <= 1e18) {
            return Err(format!(
                "camera.eye is {:.3e} from camera.target; at most 1e18 keeps camera rays finite",
                view.length()
            ));
        }
        if !(view.cross(up).length() > 1e-6 * view.length() * up.length()) {
            return Err("camera.up is parallel to the view direction (or zero)".into());
        }
        finite3("background", self.background)?;
        if !(self.ambient.is_finite() && self.ambient >= 0.0) {
            return Err(format!("ambient {} must be finite and >= 0", self.ambient));
        }
        if self.frames == 0 {
            return Err("frames must be at least 1".into());
        }
        for (i, l) in self.lights.iter().enumerate() {
            let (color, intensity) = match l {
                LightDesc::Point {
                    position,
                    color,
                    intensity,
                    range,
                } => {
                    finite3(&format!("lights[{i}].position"), *position)?;
                    if let Some(r) = range {
                        if !(r.is_finite() && *r > 0.0) {
                            return Err(format!("lights[{i}].range {r} must be finite and > 0"));
                        }
                    }
                    (color, intensity)
                }
                LightDesc::Directional {
                    direction,
                    color,
                    intensity,
                } => {
                    finite3(&format!("lights[{i}].direction"), *direction)?;
                    if !(Vec3::from(*direction).length() > 0.0) {
                        return Err(format!("lights[{i}].direction is zero"));
                    }
                    (color, intensity)
                }
            };
            if !color.iter().all(|c| c.is_finite() && *c >= 0.0) {
                return Err(format!(
                    "lights[{i}].color {color:?} must be finite and >= 0"
                ));
            }
            if !(intensity.is_finite() && *intensity >= 0.0) {
                return Err(format!(
                    "lights[{i}].intensity {intensity} must be finite and >= 0"
                ));
            }
        }
        for (name, m) in &self.materials {
            if !m.color.iter().all(|c| (0.0..=1.0).contains(c)) {
                return Err(format!(
                    "materials.{name}.color {:?} must lie in [0, 1]",
                    m.color
                ));
            }
        }
        for (name, m) in &self.meshes {
            let baked = crate::format::is_lsb_path(&m.path);
            if baked && (m.n.is_some() || m.depth.is_some()) {
                return Err(format!(
                    "meshes.{name}: n and depth are fixed in the baked file {}; remove them",
                    m.path.display()
                ));
            }
        }
        for (i, inst) in self.instances.iter().enumerate() {
            if !self.meshes.contains_key(&inst.mesh) {
                return Err(format!(
                    "instances[{i}]: no mesh named {:?} (meshes: {})",
                    inst.mesh,
                    names(self.meshes.keys())
                ));
            }
            if let Some(m) = &inst.material {
                if !self.materials.contains_key(m) {
                    return Err(format!(
                        "instances[{i}]: no material named {m:?} (materials: {})",
                        names(self.materials.keys())
                    ));
                }
            }
            let t = &inst.transform;
            if t.matrix.is_some()
                && (t.translation.is_some() || t.rotation.is_some() || t.scale.is_some())
            {
                return Err(format!(
                    "instances[{i}].transform: matrix excludes translation, rotation and scale"
                ));
            }
            if let Some(Ok(keys)) = inst.animation.as_ref().map(|a| match a {
                AnimationDesc::Keyframes(k) => Ok(k),
                AnimationDesc::Velocity { .. } => Err(()),
            }) {
                if keys.is_empty() {
                    return Err(format!("instances[{i}].animation: no keyframes"));
                }
                if !keys.windows(2).all(|w| w[0].frame < w[1].frame) {
                    return Err(format!(
                        "instances[{i}].animation: keyframe frames must increase"
                    ));
                }
            }
        }
        Ok(())
    }
}

fn names<'a>(k: impl Iterator<Item = &'a String>) -> String {
    let v: Vec<&str> = k.map(|s| s.as_str()).collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

fn finite3(what: &str, v: [f32; 3]) -> Result<(), String> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(format!("{what} {v:?} is not finite"))
    }
}
