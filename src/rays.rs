//! The text form of ray queries used by `lsrender rays`: one ray per line,
//! `ox oy oz dx dy dz [tmin tmax]`, in the mesh's (source) coordinates.

use glam::{DVec3, Vec3};

use crate::trace::Ray;

/// One parsed input line.
#[derive(Debug, Clone, PartialEq)]
pub enum RayLine {
    /// Empty or a `#` comment.
    Blank,
    Ray(Ray),
}

/// Parses a line; `frame_offset` is the asset's (source = local + offset), so
/// the ray comes back in the asset's local frame.
pub fn parse_ray(line: &str, frame_offset: [f64; 3]) -> Result<RayLine, String> {
    let line = line.split('#').next().unwrap_or("").trim();
    if line.is_empty() {
        return Ok(RayLine::Blank);
    }
    let mut v = [0f64; 8];
    let mut count = 0;
    for (i, tok) in line.split_whitespace().enumerate() {
        if i >= 8 {
            return Err(format!("expected 6 or 8 numbers, found more: {line:?}"));
        }
        v[i] = tok
            .parse()
            .map_err(|_| format!("field {} is not a number: {tok:?}", i + 1))?;
        count = i + 1;
    }
    let (tmin, tmax) = match count {
        6 => (0.0, f32::INFINITY),
        8 => (v[6] as f32, v[7] as f32),
        _ => {
            return Err(format!(
                "expected 6 or 8 numbers (ox oy oz dx dy dz [tmin tmax]), found {count}"
            ))
        }
    };
    let origin = (DVec3::new(v[0], v[1], v[2]) - DVec3::from(frame_offset)).as_vec3();
    let dir = Vec3::new(v[3] as f32, v[4] as f32, v[5] as f32);
    Ok(RayLine::Ray(Ray {
        origin,
        dir,
        tmin,
        tmax,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_six_or_eight_numbers() {
        let r = parse_ray("1 2 3  0 0 -1", [1.0, 0.0, 0.0]).unwrap();
        assert_eq!(
            r,
            RayLine::Ray(Ray::new(Vec3::new(0.0, 2.0, 3.0), -Vec3::Z))
        );
        let RayLine::Ray(r) = parse_ray("0 0 0 1 0 0 0.5 inf", [0.0; 3]).unwrap() else {
            panic!()
        };
        assert_eq!((r.tmin, r.tmax), (0.5, f32::INFINITY));
        assert_eq!(parse_ray("  # comment", [0.0; 3]).unwrap(), RayLine::Blank);
        assert!(parse_ray("0 0 0 1 0", [0.0; 3])
            .unwrap_err()
            .contains("found 5"));
        assert!(parse_ray("0 0 x 1 0 0", [0.0; 3])
            .unwrap_err()
            .contains("field 3"));
    }
}
