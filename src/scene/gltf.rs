//! glTF/GLB files as scenes: every node of the default scene that references
//! a mesh becomes an instance of that mesh's one baked asset (a node with
//! `EXT_mesh_gpu_instancing` becomes one instance per listed transform).
//!
//! The camera is the first perspective camera node, else one that frames the
//! scene's bounds; lights are the `KHR_lights_punctual` nodes (intensities
//! taken as given), else one directional light from above. A mesh's material
//! is its first primitive's base colour factor. Nodes whose transform is
//! singular (scale 0 hides a node) are skipped.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use glam::{DAffine3, DVec3, Vec3};

use super::{cache, Camera, Instance, Light, LoadOptions, LoadTimes, Placed, Scene, SceneAsset};
use crate::mesh::gltf::{holds_triangles, mesh, read, walk_meshes, walk_nodes};
use crate::mesh::MeshError;

pub(super) fn load(
    path: &Path,
    opts: &LoadOptions,
    on_bake: &mut dyn FnMut(&str),
) -> Result<Scene> {
    let t = Instant::now();
    let (doc, buffers) = read(path)?;
    let mut placements: Vec<(usize, DAffine3)> = Vec::new();
    let mut camera = None;
    let mut lights = Vec::new();
    let err = |m: String| MeshError::Parse {
        path: path.to_owned(),
        line: None,
        message: m,
    };
    // Placed as a flattened mesh is (meshes of points or lines only have
    // nothing a ray can hit).
    walk_meshes(path, &doc, &buffers, &mut |m, world| {
        if m.primitives().any(|p| holds_triangles(p.mode())) {
            placements.push((m.index(), DAffine3::from_mat4(*world)));
        }
        Ok(())
    })?;
    walk_nodes(path, &doc, &mut |node, world| {
        // Like a mesh's, a singular node places no camera or light.
        let placed = super::check_affine(&DAffine3::from_mat4(*world)).is_ok();
        if let (None, Some(c), true) = (&camera, node.camera(), placed) {
            if let ::gltf::camera::Projection::Perspective(p) = c.projection() {
                let fov = p.yfov();
                if !(fov > 0.0 && fov < std::f32::consts::PI) {
                    return Err(err(format!(
                        "camera {}: yfov {fov} must be between 0 and pi radians",
                        c.index()
                    )));
                }
                camera = Some((*world, fov, p.aspect_ratio()));
            }
        }
        if let (Some(l), true) = (node.light(), placed) {
            let power = Vec3::from(l.color()) * l.intensity();
            if !(power.is_finite() && power.min_element() >= 0.0) {
                return Err(err(format!(
                    "light {}: colour × intensity {power} must be finite and >= 0",
                    l.index()
                )));
            }
            match l.kind() {
                ::gltf::khr_lights_punctual::Kind::Directional => lights.push(Light::Directional {
                    towards: world.transform_vector3(DVec3::Z).normalize().as_vec3(),
                    radiance: power,
                }),
                ::gltf::khr_lights_punctual::Kind::Point
                | ::gltf::khr_lights_punctual::Kind::Spot { .. } => lights.push(Light::Point {
                    position: world.transform_point3(DVec3::ZERO).as_vec3(),
                    power,
                    range: l.range().unwrap_or(f32::INFINITY),
                }),
            }
        }
        Ok(())
    })?;
    placements.retain(|(_, m)| super::check_affine(m).is_ok());
    let parse = t.elapsed().as_secs_f64();
    let mut times = LoadTimes {
        parse,
        ..LoadTimes::default()
    };
    // One asset per used mesh, in order of first use.
    let mut used: Vec<usize> = Vec::new();
    for (m, _) in &placements {
        if !used.contains(m) {
            used.push(*m);
        }
    }
    // One content hash serves every mesh's cache check.
    let t = std::time::Instant::now();
    let hash =
        crate::bake::source_hash(path).with_context(|| format!("reading {}", path.display()))?;
    times.check += t.elapsed().as_secs_f64();
    let mut assets = Vec::with_capacity(used.len());
    let mut materials = Vec::with_capacity(used.len() + 1);
    for &k in &used {
        let (asset, origin) = cache::resolve_part(
            path,
            Some((k, hash)),
            None,
            opts.cache_dir.as_deref(),
            &mut || Ok(mesh(path, &doc, &buffers, k)?),
            on_bake,
        )
        .with_context(|| format!("{}: mesh {k}", path.display()))?;
        times.check += origin.check_seconds;
        times.bake += origin.bake_seconds;
        times.open += origin.open_seconds;
        let gm = doc.meshes().nth(k).expect("used mesh exists");
        let color = gm.primitives().next().map_or([0.8; 4], |p| {
            p.material().pbr_metallic_roughness().base_color_factor()
        });
        materials.push(Vec3::new(color[0], color[1], color[2]));
        assets.push(SceneAsset {
            name: gm.name().map_or(format!("mesh{k}"), |n| n.to_owned()),
            asset,
            origin,
        });
    }
    materials.push(Vec3::splat(0.8));
    // Like singular node transforms, ones beyond f32's range place nothing.
    let (instances, placed): (Vec<Instance>, Vec<Placed>) = placements
        .iter()
        .filter_map(|(m, transform)| {
            let a = used.iter().position(|u| u == m).expect("used") as u32;
            let instance = Instance {
                asset: a,
                material: a,
                motion: None,
            };
            let p = Placed::new(&assets[a as usize].asset, *transform).ok()?;
            Some((instance, p))
        })
        .unzip();
    let camera = match camera {
        Some((world, yfov, aspect)) => {
            let eye = world.transform_point3(DVec3::ZERO).as_vec3();
            let forward = world.transform_vector3(-DVec3::Z).as_vec3();
            let width = 640u32;
            let height = aspect.map_or(480, |a| {
                ((width as f32 / a).round() as u32).clamp(1, 1 << 15)
            });
            Camera {
                eye,
                target: eye + forward,
                up: world.transform_vector3(DVec3::Y).as_vec3(),
                fov: yfov.to_degrees(),
                width,
                height,
            }
        }
        None => framing(&assets, &instances, &placed),
    };
    if lights.is_empty() {
        lights.push(Light::Directional {
            towards: Vec3::new(0.3, 1.0, 0.5).normalize(),
            radiance: Vec3::ONE,
        });
    }
    Ok(Scene {
        path: path.to_owned(),
        camera,
        output: path.with_extension("png"),
        background: Vec3::splat(0.05),
        ambient: 0.15,
        frames: 1,
        lights,
        materials,
        assets,
        instances,
        placed,
        times,
    })
}

/// A camera looking at the instances' bounds from the front, above.
fn framing(assets: &[SceneAsset], instances: &[Instance], placed: &[Placed]) -> Camera {
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for (i, p) in instances.iter().zip(placed) {
        let b = p.world_box(&assets[i.asset as usize].asset);
        lo = lo.min(b.min.as_dvec3());
        hi = hi.max(b.max.as_dvec3());
    }
    if !lo.is_finite() {
        (lo, hi) = (DVec3::splat(-1.0), DVec3::ONE);
    }
    let center = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-6);
    let fov = 40.0f64;
    let dist = radius / (fov.to_radians() * 0.5).sin();
    let eye = center + DVec3::new(0.35, 0.45, 1.0).normalize() * dist;
    Camera {
        eye: eye.as_vec3(),
        target: center.as_vec3(),
        up: Vec3::Y,
        fov: fov as f32,
        width: 640,
        height: 480,
    }
}
