//! The triangle meshes the renderer draws its primitives with: each
//! primitive tessellated once, round ones as finely as their size needs.

use nalgebra::Vector3;

use crate::sim::objects::Primitive;

/// A primitive's triangles in its own frame, built once per distinct
/// primitive: the unique vertices (position, normal) and a triangle list
/// over them, in the order [`triangulate`] emits them.
#[derive(Debug)]
pub(super) struct Mesh {
    pub(super) primitive: Primitive,
    pub(super) vertices: Vec<Vert>,
    pub(super) indices: Vec<u32>,
}

impl Mesh {
    pub(super) fn new(primitive: Primitive) -> Self {
        let mut vertices = Vec::new();
        let mut indices = Vec::new();
        let mut index_of = std::collections::HashMap::new();
        triangulate(&primitive, &mut |v: Vert| {
            // Bit patterns, so only exact duplicates (shared corners of the
            // strips) merge and every vertex keeps its exact value.
            let key = [v.0.x, v.0.y, v.0.z, v.1.x, v.1.y, v.1.z].map(f64::to_bits);
            let i = *index_of.entry(key).or_insert_with(|| {
                vertices.push(v);
                (vertices.len() - 1) as u32
            });
            indices.push(i);
        });
        Self {
            primitive,
            vertices,
            indices,
        }
    }
}

/// Emits the triangles of one primitive in its own frame, three vertices
/// (position, normal) per triangle.
fn triangulate(primitive: &Primitive, emit: &mut impl FnMut(Vert)) {
    let mut tri = |a: Vert, b: Vert, d: Vert| {
        emit(a);
        emit(b);
        emit(d);
    };
    match *primitive {
        Primitive::Cuboid { half_m } => {
            let h = Vector3::from(half_m);
            for axis in 0..3 {
                for sign in [-1.0, 1.0] {
                    let mut n = Vector3::zeros();
                    n[axis] = sign;
                    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                    let corner = |su: f64, sv: f64| {
                        let mut p = Vector3::zeros();
                        p[axis] = sign * h[axis];
                        p[u] = su * h[u];
                        p[v] = sv * h[v];
                        (p, n)
                    };
                    tri(corner(-1.0, -1.0), corner(1.0, -1.0), corner(1.0, 1.0));
                    tri(corner(-1.0, -1.0), corner(1.0, 1.0), corner(-1.0, 1.0));
                }
            }
        }
        Primitive::Ball { radius_m } => {
            let n = segments(radius_m);
            sphere_band(&mut tri, radius_m, 0.0, 0.0, n, n);
        }
        Primitive::Capsule {
            half_length_m,
            radius_m,
        } => {
            let n = segments(radius_m);
            sphere_band(&mut tri, radius_m, half_length_m, -half_length_m, n, n);
            cylinder_side(&mut tri, radius_m, half_length_m, n);
        }
        Primitive::Cylinder {
            half_length_m,
            radius_m,
        } => {
            let seg = segments(radius_m);
            cylinder_side(&mut tri, radius_m, half_length_m, seg);
            for sign in [-1.0, 1.0] {
                let n = Vector3::new(0.0, 0.0, sign);
                for i in 0..seg {
                    let a0 = i as f64 * std::f64::consts::TAU / seg as f64;
                    let a1 = (i + 1) as f64 * std::f64::consts::TAU / seg as f64;
                    let z = sign * half_length_m;
                    tri(
                        (Vector3::new(0.0, 0.0, z), n),
                        (Vector3::new(radius_m * a0.cos(), radius_m * a0.sin(), z), n),
                        (Vector3::new(radius_m * a1.cos(), radius_m * a1.sin(), z), n),
                    );
                }
            }
        }
    }
}

pub(super) type Vert = (Vector3<f64>, Vector3<f64>);

/// How far a round primitive's facets may fall inside its surface: what 16
/// segments leave on the 32 mm balls and 35 mm forearm (0.6–0.7 mm, half a
/// pixel of the scene camera at the table).
const MAX_SAGITTA_M: f64 = 0.5e-3;

/// Segments around (and rings over) a round primitive of `radius_m`: the
/// fewest whose facets stay within [`MAX_SAGITTA_M`] of the surface, even,
/// between 8 and 16. The fingers' 7–9 mm links take 10 (40 % of the
/// triangles they had at 16: the CPU renderer's vertex work was most of a
/// frame).
fn segments(radius_m: f64) -> usize {
    let ratio = 1.0 - MAX_SAGITTA_M / radius_m.max(MAX_SAGITTA_M);
    let n = (std::f64::consts::PI / ratio.clamp(-1.0, 1.0).acos()).ceil();
    let n = if n.is_finite() { n as usize } else { 16 };
    n.next_multiple_of(2).clamp(8, 16)
}

/// A UV sphere split at the equator: the upper half centred at `z_top`, the
/// lower at `z_bottom` (equal for a ball, apart for a capsule).
fn sphere_band(
    tri: &mut impl FnMut(Vert, Vert, Vert),
    r: f64,
    z_top: f64,
    z_bottom: f64,
    rings: usize,
    seg: usize,
) {
    let point = |ring: usize, s: usize, centre: f64| -> Vert {
        let theta = std::f64::consts::PI * ring as f64 / rings as f64;
        let phi = std::f64::consts::TAU * s as f64 / seg as f64;
        let n = Vector3::new(
            theta.sin() * phi.cos(),
            theta.sin() * phi.sin(),
            theta.cos(),
        );
        (n * r + Vector3::new(0.0, 0.0, centre), n)
    };
    for ring in 0..rings {
        let centre = if ring < rings / 2 { z_top } else { z_bottom };
        for s in 0..seg {
            let a = point(ring, s, centre);
            let b = point(ring, s + 1, centre);
            let c = point(ring + 1, s + 1, centre);
            let d = point(ring + 1, s, centre);
            tri(a, b, c);
            tri(a, c, d);
        }
    }
}

fn cylinder_side(tri: &mut impl FnMut(Vert, Vert, Vert), r: f64, half: f64, seg: usize) {
    for i in 0..seg {
        let a0 = i as f64 * std::f64::consts::TAU / seg as f64;
        let a1 = (i + 1) as f64 * std::f64::consts::TAU / seg as f64;
        let n0 = Vector3::new(a0.cos(), a0.sin(), 0.0);
        let n1 = Vector3::new(a1.cos(), a1.sin(), 0.0);
        let p = |n: Vector3<f64>, z: f64| (n * r + Vector3::new(0.0, 0.0, z), n);
        tri(p(n0, -half), p(n1, -half), p(n1, half));
        tri(p(n0, -half), p(n1, half), p(n0, half));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fingers' links get fewer facets than the objects, none beyond
    /// the allowed sagitta unless capped at 16.
    #[test]
    fn round_primitives_take_the_segments_their_size_needs() {
        assert_eq!(segments(0.008), 10);
        assert_eq!(segments(0.032), 16);
        assert_eq!(segments(0.002), 8);
        assert_eq!(segments(f64::NAN), 8);
        for r_mm in [3.0, 5.0, 7.5, 9.0, 12.0, 20.0] {
            let r = r_mm * 1e-3;
            let n = segments(r);
            let sagitta = r * (1.0 - (std::f64::consts::PI / n as f64).cos());
            assert!(n == 16 || sagitta <= MAX_SAGITTA_M, "{r_mm} mm: {n}");
        }
        let ball = |r| Mesh::new(Primitive::Ball { radius_m: r }).indices.len() / 3;
        assert_eq!((ball(0.008), ball(0.032)), (200, 512));
    }
}
