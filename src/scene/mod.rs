//! A scene: camera, lights, materials, the baked assets its instances use, and
//! each instance's transform per animation frame.
//!
//! Loading resolves only the meshes some instance uses (others are neither
//! baked nor opened) and keeps each asset mapped once however many instances
//! share it.

pub mod cache;
pub mod desc;
mod gltf;
mod placed;

pub use placed::{asset_to_world, Placed};

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use glam::{DAffine3, DMat3, DQuat, DVec3, Vec3};

use crate::bake::Params;
use crate::format::Asset;
use desc::{AnimationDesc, LightDesc, RotationDesc, ScaleDesc, SceneDesc, TransformDesc};

/// A pinhole camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub eye: Vec3,
    pub target: Vec3,
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub fov: f32,
    pub width: u32,
    pub height: u32,
}

#[derive(Debug, Clone, Copy)]
pub enum Light {
    /// `power` = colour × intensity, divided by the squared distance.
    Point {
        position: Vec3,
        power: Vec3,
        range: f32,
    },
    /// `towards` points from the scene to the light (unit length).
    Directional { towards: Vec3, radiance: Vec3 },
}

/// An asset some instance uses.
pub struct SceneAsset {
    pub name: String,
    pub asset: Asset,
    pub origin: cache::Origin,
}

/// Motion over the frames; see [`desc::AnimationDesc`].
#[derive(Debug, Clone)]
pub enum Animation {
    Velocity {
        linear: DVec3,
        axis: DVec3,
        radians: f64,
        pivot: DVec3,
    },
    Keyframes(Vec<(f64, DVec3, DQuat, DVec3)>),
}

/// One use of an asset; where it stands at frame 0 is [`Scene::placed`].
#[derive(Debug, Clone)]
pub struct Instance {
    pub asset: u32,
    pub material: u32,
    /// Boxed: most instances do not move, and scenes hold thousands.
    pub motion: Option<Box<Motion>>,
}

/// How a moving instance's transform follows the frames.
#[derive(Debug, Clone)]
pub struct Motion {
    /// Source-mesh coordinates → world at frame 0.
    pub transform: DAffine3,
    pub animation: Animation,
}

/// Seconds per loading phase.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LoadTimes {
    pub parse: f64,
    /// Hashing sources to check cached bakes.
    pub check: f64,
    pub bake: f64,
    pub open: f64,
}

pub struct Scene {
    pub path: PathBuf,
    pub camera: Camera,
    /// Resolved against the scene file's folder.
    pub output: PathBuf,
    pub background: Vec3,
    pub ambient: f32,
    pub frames: u32,
    pub lights: Vec<Light>,
    /// Diffuse albedo per material; the last one is the default grey.
    pub materials: Vec<Vec3>,
    pub assets: Vec<SceneAsset>,
    pub instances: Vec<Instance>,
    /// Each instance's placement at frame 0 (index = instance; a moving one's
    /// as [`Scene::placed_at`] gives it), kept apart so a world where nothing
    /// moves borrows it whole.
    pub placed: Vec<Placed>,
    pub times: LoadTimes,
}

/// Options for [`Scene::load`].
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Replaces the default places of cached bakes.
    pub cache_dir: Option<PathBuf>,
}

impl Scene {
    /// A scene of one instance of `asset` whose world is the asset's own
    /// frame (source coordinates less the header's `frame_offset`, exactly:
    /// the instance transform cancels the offset), without lights: for ray
    /// queries shifted into that frame, as the asset's CPU queries are.
    pub fn of_asset(path: &Path, asset: Asset) -> Scene {
        let offset = DVec3::from(asset.header().frame_offset);
        let placed = vec![Placed::new(&asset, DAffine3::from_translation(-offset))
            .expect("a translation by the asset's own offset is in range")];
        let name = path
            .file_stem()
            .map_or("asset".into(), |s| s.to_string_lossy().into_owned());
        Scene {
            path: path.to_owned(),
            camera: Camera {
                eye: Vec3::Z,
                target: Vec3::ZERO,
                up: Vec3::Y,
                fov: 45.0,
                width: 1,
                height: 1,
            },
            output: PathBuf::new(),
            background: Vec3::ZERO,
            ambient: 0.0,
            frames: 1,
            lights: Vec::new(),
            materials: vec![Vec3::splat(0.8)],
            assets: vec![SceneAsset {
                name,
                asset,
                origin: cache::Origin {
                    source: path.to_owned(),
                    path: path.to_owned(),
                    bake_seconds: 0.0,
                    check_seconds: 0.0,
                    open_seconds: 0.0,
                    dropped_nonfinite: 0,
                },
            }],
            placed,
            instances: vec![Instance {
                asset: 0,
                material: 0,
                motion: None,
            }],
            times: LoadTimes::default(),
        }
    }

    /// Reads a scene file (RON, or glTF/GLB) and opens (baking where needed)
    /// the assets it uses.
    pub fn load(path: &Path, opts: &LoadOptions, on_bake: &mut dyn FnMut(&str)) -> Result<Scene> {
        let ext = path.extension().map(|e| e.to_ascii_lowercase());
        if ext.as_ref().is_some_and(|e| e == "gltf" || e == "glb") {
            return gltf::load(path, opts, on_bake);
        }
        // The wrong kind of file, named as such (as RON it would fail on
        // its first byte).
        if crate::format::is_lsb_path(path) {
            bail!(
                "{} is a baked asset, not a scene: `lsrender rays {0}` answers rays against \
                 it, and a scene (.ron, .gltf, .glb) places it among its meshes",
                path.display()
            );
        }
        if crate::mesh::is_mesh_only(path) {
            bail!(
                "{} is a mesh, not a scene: a scene (.ron, .gltf, .glb) places it among its \
                 meshes, and `lsbake {0}` bakes it for `lsrender rays`",
                path.display()
            );
        }
        let t = Instant::now();
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading scene {}", path.display()))?;
        let desc = SceneDesc::parse(&text, path)?;
        let parse = t.elapsed().as_secs_f64();
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::from_desc(desc, path, dir, opts, parse, on_bake)
    }

    fn from_desc(
        desc: SceneDesc,
        path: &Path,
        dir: &Path,
        opts: &LoadOptions,
        parse: f64,
        on_bake: &mut dyn FnMut(&str),
    ) -> Result<Scene> {
        let mut times = LoadTimes {
            parse,
            ..LoadTimes::default()
        };
        let c = &desc.camera;
        let camera = Camera {
            eye: c.eye.into(),
            target: c.target.into(),
            up: c.up.into(),
            fov: c.fov,
            width: c.width,
            height: c.height,
        };
        let lights = desc
            .lights
            .iter()
            .map(|l| match *l {
                LightDesc::Point {
                    position,
                    color,
                    intensity,
                    range,
                } => Light::Point {
                    position: position.into(),
                    power: Vec3::from(color) * intensity,
                    range: range.unwrap_or(f32::INFINITY),
                },
                LightDesc::Directional {
                    direction,
                    color,
                    intensity,
                } => Light::Directional {
                    towards: -Vec3::from(direction).normalize(),
                    radiance: Vec3::from(color) * intensity,
                },
            })
            .collect();
        let material_names: Vec<&String> = desc.materials.keys().collect();
        let mut materials: Vec<Vec3> = desc.materials.values().map(|m| m.color.into()).collect();
        materials.push(Vec3::splat(0.8));
        // Only meshes that an instance uses, in order of first use.
        let mut used: Vec<&String> = Vec::new();
        for inst in &desc.instances {
            if !used.contains(&&inst.mesh) {
                used.push(&inst.mesh);
            }
        }
        let mut assets = Vec::with_capacity(used.len());
        for name in &used {
            let m = &desc.meshes[*name];
            let params = (m.n.is_some() || m.depth.is_some()).then(|| {
                let d = Params::default();
                Params {
                    n: m.n.unwrap_or(d.n),
                    depth: m.depth.unwrap_or(d.depth),
                }
            });
            let mesh_path = dir.join(&m.path);
            if !mesh_path.exists() {
                let hint = if mesh_path.to_string_lossy().contains("shared/data") {
                    " (real meshes live in ../shared/data beside the checkout; tools/fetch-dragon.sh fetches the dragon)"
                } else {
                    ""
                };
                anyhow::bail!(
                    "{}: mesh {name:?}: {} does not exist{hint}",
                    path.display(),
                    mesh_path.display()
                );
            }
            let (asset, origin) =
                cache::resolve(&mesh_path, params, opts.cache_dir.as_deref(), on_bake)
                    .with_context(|| format!("{}: mesh {name:?}", path.display()))?;
            times.check += origin.check_seconds;
            times.bake += origin.bake_seconds;
            times.open += origin.open_seconds;
            assets.push(SceneAsset {
                name: (*name).clone(),
                asset,
                origin,
            });
        }
        let mut instances = Vec::with_capacity(desc.instances.len());
        let mut placed = Vec::with_capacity(desc.instances.len());
        for (i, inst) in desc.instances.iter().enumerate() {
            let at = |what: &str| format!("{}: instances[{i}]: {what}", path.display());
            let asset = used.iter().position(|n| **n == inst.mesh).expect("used") as u32;
            let material = match &inst.material {
                Some(m) => material_names
                    .iter()
                    .position(|n| *n == m)
                    .expect("checked"),
                None => materials.len() - 1,
            } as u32;
            let transform = transform(&inst.transform).map_err(|e| anyhow::anyhow!(at(&e)))?;
            let a = &assets[asset as usize].asset;
            let h = a.header();
            let center = (Vec3::from(h.bounds_min) + Vec3::from(h.bounds_max)).as_dvec3() * 0.5
                + DVec3::from(h.frame_offset);
            let motion = inst
                .animation
                .as_ref()
                .map(|a| {
                    animation(a, transform.transform_point3(center)).map(|animation| {
                        Box::new(Motion {
                            transform,
                            animation,
                        })
                    })
                })
                .transpose()
                .map_err(|e| anyhow::anyhow!(at(&e)))?;
            let frame0 = motion.as_ref().map_or(transform, |m| m.at(0.0));
            check_affine(&frame0)
                .and_then(|()| Placed::new(a, frame0))
                .map(|p| placed.push(p))
                .map_err(|e| anyhow::anyhow!(at(&e)))?;
            instances.push(Instance {
                asset,
                material,
                motion,
            });
        }
        Ok(Scene {
            path: path.to_owned(),
            camera,
            output: dir.join(&desc.output),
            background: desc.background.into(),
            ambient: desc.ambient,
            frames: desc.frames,
            lights,
            materials,
            assets,
            instances,
            placed,
            times,
        })
    }
}

impl Scene {
    /// Whether no instance moves: every frame is frame 0.
    pub fn is_static(&self) -> bool {
        self.instances.iter().all(|i| i.motion.is_none())
    }

    /// Instance `i`'s placement at `frame`; an error where its motion makes
    /// the transform singular or not finite.
    pub fn placed_at(&self, i: usize, frame: f64) -> Result<Placed, String> {
        let inst = &self.instances[i];
        match inst.motion.as_deref() {
            None => Ok(self.placed[i]),
            Some(m) => {
                let t = m.at(frame);
                check_affine(&t)?;
                Placed::new(&self.assets[inst.asset as usize].asset, t)
            }
        }
    }
}

impl Animation {
    /// Heap bytes beyond the enum itself (keyframes).
    pub fn heap_bytes(&self) -> usize {
        match self {
            Animation::Velocity { .. } => 0,
            Animation::Keyframes(k) => {
                k.capacity() * std::mem::size_of::<(f64, DVec3, DQuat, DVec3)>()
            }
        }
    }
}

impl Motion {
    /// Source-mesh coordinates → world at `frame`.
    pub fn at(&self, frame: f64) -> DAffine3 {
        match &self.animation {
            Animation::Velocity {
                linear,
                axis,
                radians,
                pivot,
            } => {
                let spin = DAffine3::from_translation(*pivot)
                    * DAffine3::from_axis_angle(*axis, radians * frame)
                    * DAffine3::from_translation(-*pivot);
                DAffine3::from_translation(*linear * frame) * spin * self.transform
            }
            Animation::Keyframes(keys) => {
                let i = keys.partition_point(|k| k.0 <= frame);
                let (t, r, s) = if i == 0 {
                    (keys[0].1, keys[0].2, keys[0].3)
                } else if i == keys.len() {
                    let k = &keys[i - 1];
                    (k.1, k.2, k.3)
                } else {
                    let (a, b) = (&keys[i - 1], &keys[i]);
                    let w = (frame - a.0) / (b.0 - a.0);
                    (a.1.lerp(b.1, w), a.2.slerp(b.2, w), a.3.lerp(b.3, w))
                };
                DAffine3::from_scale_rotation_translation(s, r, t) * self.transform
            }
        }
    }
}

fn rotation(r: &RotationDesc) -> Result<DQuat, String> {
    let q = match *r {
        RotationDesc::Quat(q) => {
            let q = DQuat::from_array(q);
            if !(q.length() > 0.0 && q.is_finite()) {
                return Err(format!(
                    "rotation quaternion {:?} is zero or not finite",
                    q.to_array()
                ));
            }
            q.normalize()
        }
        RotationDesc::Euler(e) => {
            let [x, y, z] = e.map(f64::to_radians);
            DQuat::from_euler(glam::EulerRot::ZYX, z, y, x)
        }
        RotationDesc::AxisAngle { axis, degrees } => {
            let a = DVec3::from(axis);
            if !(a.length() > 0.0 && a.is_finite()) {
                return Err(format!("rotation axis {axis:?} is zero or not finite"));
            }
            DQuat::from_axis_angle(a.normalize(), degrees.to_radians())
        }
    };
    if !q.is_finite() {
        return Err("rotation is not finite".into());
    }
    Ok(q)
}

fn scale(s: Option<ScaleDesc>) -> DVec3 {
    match s {
        None => DVec3::ONE,
        Some(ScaleDesc::Uniform(u)) => DVec3::splat(u),
        Some(ScaleDesc::PerAxis(v)) => DVec3::from(v),
    }
}

fn trs(
    t: Option<[f64; 3]>,
    r: Option<&RotationDesc>,
    s: Option<ScaleDesc>,
) -> Result<(DVec3, DQuat, DVec3), String> {
    let t = t.map_or(DVec3::ZERO, DVec3::from);
    let r = r.map(rotation).transpose()?.unwrap_or(DQuat::IDENTITY);
    Ok((t, r, scale(s)))
}

/// A transform that maps space to space invertibly and finitely.
fn transform(t: &TransformDesc) -> Result<DAffine3, String> {
    let m = match t.matrix {
        Some(rows) => {
            if rows[3] != [0.0, 0.0, 0.0, 1.0] {
                return Err(format!(
                    "transform.matrix: last row {:?} must be [0, 0, 0, 1] (affine)",
                    rows[3]
                ));
            }
            let col = |j: usize| DVec3::new(rows[0][j], rows[1][j], rows[2][j]);
            DAffine3::from_mat3_translation(DMat3::from_cols(col(0), col(1), col(2)), col(3))
        }
        None => {
            let (tr, r, s) = trs(t.translation, t.rotation.as_ref(), t.scale)?;
            DAffine3::from_scale_rotation_translation(s, r, tr)
        }
    };
    check_affine(&m)?;
    Ok(m)
}

/// Rejects non-finite and (numerically) singular transforms.
pub fn check_affine(m: &DAffine3) -> Result<(), String> {
    let l = m.matrix3;
    if !(l.is_finite() && m.translation.is_finite()) {
        return Err("transform is not finite".into());
    }
    let scale = l.x_axis.length() * l.y_axis.length() * l.z_axis.length();
    if !(scale.is_finite() && l.determinant().is_finite()) {
        let largest = l.abs().to_cols_array().into_iter().fold(0.0, f64::max);
        return Err(format!(
            "transform leaves single precision's range (its scale overflows; largest entry {largest:e})"
        ));
    }
    if !(l.determinant().abs() > 1e-9 * scale) || scale == 0.0 {
        return Err(format!(
            "transform is singular (determinant {:e}); it must map space onto space",
            l.determinant()
        ));
    }
    Ok(())
}

fn animation(a: &AnimationDesc, pivot: DVec3) -> Result<Animation, String> {
    match a {
        AnimationDesc::Velocity {
            linear,
            axis,
            degrees,
        } => {
            let axis = DVec3::from(*axis);
            let linear = DVec3::from(*linear);
            if !(linear.is_finite() && degrees.is_finite()) {
                return Err("animation velocity is not finite".into());
            }
            if *degrees != 0.0 && !(axis.length() > 0.0 && axis.is_finite()) {
                return Err(format!(
                    "animation axis {:?} is zero or not finite",
                    axis.to_array()
                ));
            }
            Ok(Animation::Velocity {
                linear,
                axis: axis.normalize_or(DVec3::Y),
                radians: degrees.to_radians(),
                pivot,
            })
        }
        AnimationDesc::Keyframes(keys) => keys
            .iter()
            .map(|k| {
                if !k.frame.is_finite() {
                    return Err("keyframe frame is not finite".to_string());
                }
                let (t, r, s) = trs(k.translation, k.rotation.as_ref(), k.scale)?;
                check_affine(&DAffine3::from_scale_rotation_translation(s, r, t))
                    .map_err(|e| format!("keyframe at frame {}: {e}", k.frame))?;
                Ok((k.frame, t, r, s))
            })
            .collect::<Result<Vec<_>, String>>()
            .map(Animation::Keyframes),
    }
}
