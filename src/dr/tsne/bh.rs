//! Barnes–Hut repulsion: a quadtree over the embedding; a cell far enough away (side / distance
//! below θ) acts as one point at its centre of mass.

use super::RepulsiveForces;
use rayon::prelude::*;

/// Points a leaf holds before it is split.
const LEAF_POINTS: usize = 4;
/// Deeper than this the points are (nearly) identical: keep them in one leaf.
const MAX_DEPTH: usize = 48;
const NO_CHILD: u32 = u32::MAX;

struct Node {
    centre_of_mass: [f64; 2],
    mass: f64,
    /// Lower corner and side of the cell.
    corner: [f64; 2],
    side: f64,
    children: [u32; 4],
    /// Range of `order` held by a leaf (empty for inner nodes).
    points: (u32, u32),
}

struct QuadTree {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

impl QuadTree {
    fn new(y: &[[f64; 2]]) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in y {
            for d in 0..2 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let side = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(f64::MIN_POSITIVE) * (1.0 + 1e-9);
        let mut tree = QuadTree {
            nodes: Vec::with_capacity(2 * y.len() / LEAF_POINTS + 1),
            order: (0..y.len() as u32).collect(),
        };
        let mut scratch = Vec::new();
        tree.build(y, 0, y.len(), lo, side, 0, &mut scratch);
        tree
    }

    #[allow(clippy::too_many_arguments)]
    fn build(
        &mut self,
        y: &[[f64; 2]],
        start: usize,
        end: usize,
        corner: [f64; 2],
        side: f64,
        depth: usize,
        scratch: &mut Vec<u32>,
    ) -> u32 {
        let mut com = [0.0f64; 2];
        for &i in &self.order[start..end] {
            com[0] += y[i as usize][0];
            com[1] += y[i as usize][1];
        }
        let mass = (end - start) as f64;
        let id = self.nodes.len() as u32;
        self.nodes.push(Node {
            centre_of_mass: [com[0] / mass, com[1] / mass],
            mass,
            corner,
            side,
            children: [NO_CHILD; 4],
            points: (start as u32, end as u32),
        });
        if end - start <= LEAF_POINTS || depth >= MAX_DEPTH {
            return id;
        }
        let half = side / 2.0;
        let mid = [corner[0] + half, corner[1] + half];
        let quadrant = |p: &[f64; 2]| (p[0] >= mid[0]) as usize + 2 * (p[1] >= mid[1]) as usize;
        // Stable partition into the four quadrants, so the layout is reproducible.
        scratch.clear();
        let mut bounds = [start; 5];
        for q in 0..4 {
            for &i in &self.order[start..end] {
                if quadrant(&y[i as usize]) == q {
                    scratch.push(i);
                }
            }
            bounds[q + 1] = start + scratch.len();
        }
        self.order[start..end].copy_from_slice(scratch);
        self.nodes[id as usize].points = (0, 0);
        for q in 0..4 {
            if bounds[q + 1] > bounds[q] {
                let c = [
                    corner[0] + half * (q & 1) as f64,
                    corner[1] + half * (q >> 1) as f64,
                ];
                let child = self.build(y, bounds[q], bounds[q + 1], c, half, depth + 1, scratch);
                self.nodes[id as usize].children[q] = child;
            }
        }
        id
    }

    /// Σⱼ≠ᵢ qᵢⱼ² (yᵢ − yⱼ) and Σⱼ≠ᵢ qᵢⱼ for the point `i`.
    fn forces_on(
        &self,
        y: &[[f64; 2]],
        i: usize,
        theta2: f64,
        stack: &mut Vec<u32>,
    ) -> ([f64; 2], f64) {
        let yi = y[i];
        let (mut f, mut z) = ([0.0f64; 2], 0.0f64);
        let mut add = |d: [f64; 2], mass: f64| {
            let q = 1.0 / (1.0 + d[0] * d[0] + d[1] * d[1]);
            z += mass * q;
            f[0] += mass * q * q * d[0];
            f[1] += mass * q * q * d[1];
        };
        stack.clear();
        stack.push(0);
        while let Some(id) = stack.pop() {
            let node = &self.nodes[id as usize];
            if node.points.1 > node.points.0 || node.children == [NO_CHILD; 4] {
                for &j in &self.order[node.points.0 as usize..node.points.1 as usize] {
                    if j as usize != i {
                        let yj = y[j as usize];
                        add([yi[0] - yj[0], yi[1] - yj[1]], 1.0);
                    }
                }
                continue;
            }
            let d = [
                yi[0] - node.centre_of_mass[0],
                yi[1] - node.centre_of_mass[1],
            ];
            let d2 = d[0] * d[0] + d[1] * d[1];
            let inside =
                (0..2).all(|k| yi[k] >= node.corner[k] && yi[k] <= node.corner[k] + node.side);
            if !inside && node.side * node.side < theta2 * d2 {
                add(d, node.mass);
            } else {
                stack.extend(node.children.iter().rev().filter(|&&c| c != NO_CHILD));
            }
        }
        (f, z)
    }
}

/// Repulsive forces by Barnes–Hut with opening angle `theta` (0 = exact, all pairs).
pub(crate) fn repulsive_forces(y: &[[f64; 2]], theta: f64) -> RepulsiveForces {
    if y.is_empty() {
        return RepulsiveForces {
            forces: Vec::new(),
            z: 0.0,
        };
    }
    let tree = QuadTree::new(y);
    let theta2 = theta * theta;
    let per_point: Vec<([f64; 2], f64)> = (0..y.len())
        .into_par_iter()
        .map_init(Vec::new, |stack, i| tree.forces_on(y, i, theta2, stack))
        .collect();
    RepulsiveForces {
        z: per_point.iter().map(|p| p.1).sum(),
        forces: per_point.into_iter().map(|p| p.0).collect(),
    }
}
