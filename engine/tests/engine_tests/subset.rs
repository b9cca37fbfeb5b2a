//! Ray queries over marked BVH subtrees (`trace::subset`) against the full traversal and
//! against brute force over the marked leaves' triangles.
use glam::Vec3A;
use obvhs::triangle::Triangle;
use viswarp_engine::trace::{BitSet, PartMask, TriangleSet};

/// Seeded xorshift64*, uniform in [0, 1).
struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let r = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (r >> 40) as f32 / (1u64 << 24) as f32
    }

    fn point(&mut self, lo: f32, hi: f32) -> Vec3A {
        Vec3A::new(self.next(), self.next(), self.next()) * (hi - lo) + Vec3A::splat(lo)
    }
}

/// Small triangles scattered in a 2 m cube, parts 2..6.
fn soup(rng: &mut XorShift, n: usize) -> TriangleSet {
    let mut tris = Vec::with_capacity(n);
    for _ in 0..n {
        let c = rng.point(-1.0, 1.0);
        tris.push(Triangle {
            v0: c + rng.point(-0.08, 0.08),
            v1: c + rng.point(-0.08, 0.08),
            v2: c + rng.point(-0.08, 0.08),
        });
    }
    let part = (0..n).map(|i| 2 + (i % 5) as u16).collect();
    TriangleSet::build(tris, part, vec![0.5; n])
}

/// The leaves holding a random quarter of the slots, and every node above them.
fn marks(rng: &mut XorShift, set: &TriangleSet) -> (BitSet, Vec<bool>) {
    let plan = set.topology_plan();
    let nodes = set.bvh.as_ref().unwrap().nodes.len();
    let mut marked = BitSet::default();
    marked.reset(nodes);
    let mut in_leaf = vec![false; set.len()];
    let leaf_of = plan.leaf_of_slot();
    let bvh = set.bvh.as_ref().unwrap();
    for &leaf in leaf_of {
        if rng.next() < 0.25 {
            let mut i = leaf;
            let leaf = &bvh.nodes[i as usize];
            for k in leaf.first_index..leaf.first_index + leaf.prim_count {
                in_leaf[k as usize] = true;
            }
            loop {
                marked.insert(i);
                if i == 0 {
                    break;
                }
                i = plan.parent()[i as usize];
            }
        }
    }
    (marked, in_leaf)
}

/// Closest hit with `t < tmax` over the flagged triangles, by brute force.
fn brute_closest(set: &TriangleSet, flagged: &[bool], o: Vec3A, d: Vec3A, tmax: f32) -> f32 {
    let ray = obvhs::ray::Ray::new(o, d, 0.0, tmax);
    (0..set.len())
        .filter(|&k| flagged[k])
        .map(|k| set.tris[k].intersect(&ray))
        .filter(|&t| t < tmax)
        .fold(f32::INFINITY, f32::min)
}

fn rays(rng: &mut XorShift, n: usize) -> Vec<(Vec3A, Vec3A)> {
    (0..n)
        .map(|_| {
            let o = rng.point(-3.0, 3.0);
            let target = rng.point(-1.0, 1.0);
            (o, (target - o).normalize())
        })
        .collect()
}

#[test]
fn marked_closest_hit_is_the_closest_among_the_marked_leaves() {
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    let set = soup(&mut rng, 3000);
    let (marked, in_leaf) = marks(&mut rng, &set);
    let (mut hits, mut misses) = (0, 0);
    for (o, d) in rays(&mut rng, 4000) {
        for tmax in [f32::INFINITY, 3.0] {
            let got = set.closest_hit_marked(&marked, o, d, tmax);
            let want = brute_closest(&set, &in_leaf, o, d, tmax);
            match got {
                Some((t, k)) => {
                    hits += 1;
                    assert_eq!(t, want, "ray {o} → {d}");
                    assert!(in_leaf[k], "hit {k} outside the marked leaves");
                }
                None => {
                    misses += 1;
                    assert_eq!(want, f32::INFINITY, "ray {o} → {d}: missed a hit");
                }
            }
        }
    }
    assert!(hits > 500 && misses > 500, "{hits} hits, {misses} misses");
}

#[test]
fn every_node_marked_is_the_full_traversal() {
    let mut rng = XorShift(0xD1B5_4A32_D192_ED03);
    let set = soup(&mut rng, 2000);
    let mut all = BitSet::default();
    let nodes = set.bvh.as_ref().unwrap().nodes.len();
    all.reset(nodes);
    for i in 0..nodes as u32 {
        all.insert(i);
    }
    let mut hits = 0;
    for (o, d) in rays(&mut rng, 4000) {
        let full = set.closest_hit(o, d, f32::INFINITY);
        assert_eq!(set.closest_hit_marked(&all, o, d, f32::INFINITY), full);
        hits += full.is_some() as usize;
        // Cut short in front of the full hit: nothing.
        if let Some((t, _)) = full {
            assert_eq!(set.closest_hit_marked(&all, o, d, t), None);
        }
    }
    assert!(hits > 1000, "{hits} hits");
    // Nothing marked: nothing hit, where the full traversal hits.
    let mut none = BitSet::default();
    none.reset(nodes);
    for (o, d) in rays(&mut rng, 200) {
        assert_eq!(set.closest_hit_marked(&none, o, d, f32::INFINITY), None);
    }
}

#[test]
fn marked_any_hit_in_a_mask_matches_brute_force() {
    let mut rng = XorShift(0x2545_F491_4F6C_DD1D);
    let set = soup(&mut rng, 3000);
    let (marked, in_leaf) = marks(&mut rng, &set);
    let node_parts = set.node_parts();
    let mask: PartMask = [3u16, 5].into_iter().collect();
    let flagged: Vec<bool> = (0..set.len())
        .map(|k| in_leaf[k] && mask.contains(set.part[k]))
        .collect();
    let (mut yes, mut no) = (0, 0);
    for (o, d) in rays(&mut rng, 4000) {
        let want = brute_closest(&set, &flagged, o, d, f32::INFINITY).is_finite();
        let got = set.hits_any_in_marked(&marked, &node_parts, o, d, &mask);
        assert_eq!(got, want, "ray {o} → {d}");
        // Without the parts (another topology's), only the marks prune.
        assert_eq!(set.hits_any_in_marked(&marked, &[], o, d, &mask), want);
        // The pruned unmarked query is the plain one.
        assert_eq!(
            set.hits_any_in_pruned(&node_parts, o, d, &mask),
            set.hits_any_in(o, d, &mask)
        );
        if want {
            yes += 1;
        } else {
            no += 1;
        }
    }
    assert!(yes > 300 && no > 300, "{yes} hits, {no} misses");
}

#[test]
fn a_set_copied_over_another_build_keeps_its_traversal_bound() {
    // A worker's scratch is copied over when the template is rebuilt. obvhs sizes its
    // traversal stacks by `max_depth` (at least 96; more for a deep hostile build), so
    // a copy must not keep the old build's.
    let mut rng = XorShift(0x5851_F42D_4C95_7F2D);
    let mut deep = soup(&mut rng, 3000);
    deep.bvh.as_mut().unwrap().max_depth = 300;
    let mut copy = soup(&mut rng, 4);
    copy.copy_from(&deep);
    assert_eq!(copy.bvh.as_ref().unwrap().max_depth, 300);
    // The subset kernels size theirs by the exact height, which the copy keeps too.
    assert_eq!(copy.bvh_height(), deep.bvh_height());
    assert!(
        deep.bvh_height() > 4 && deep.bvh_height() < 96,
        "{}",
        deep.bvh_height()
    );
    let mut all = BitSet::default();
    let nodes = deep.bvh.as_ref().unwrap().nodes.len();
    all.reset(nodes);
    for i in 0..nodes as u32 {
        all.insert(i);
    }
    for (o, d) in rays(&mut rng, 500) {
        assert_eq!(
            copy.closest_hit_marked(&all, o, d, f32::INFINITY),
            deep.closest_hit(o, d, f32::INFINITY)
        );
    }
}

/// `TriangleSet::bounds_of_parts` (whole subtrees taken from their boxes) is the union of
/// the boxes of the mask's triangles, for every mask and with no node parts at all.
#[test]
fn bounds_of_parts_is_the_union_of_the_masks_triangles() {
    let mut rng = XorShift(0x1405_7B7E_F767_814F);
    let set = soup(&mut rng, 2000);
    let node_parts = set.node_parts();
    for bits in 0u32..32 {
        let mut mask = PartMask::default();
        for p in 0..5u16 {
            if bits & (1 << p) != 0 {
                mask.insert(2 + p);
            }
        }
        let want = (0..set.len())
            .filter(|&k| mask.contains(set.part[k]))
            .fold(obvhs::aabb::Aabb::INVALID, |b, k| {
                b.union(&set.tris[k].aabb())
            });
        for parts in [&node_parts[..], &[]] {
            let got = set.bounds_of_parts(&mask, parts);
            assert_eq!((got.min, got.max), (want.min, want.max), "mask {bits:05b}");
        }
    }
}

#[test]
fn searches_of_one_cluster_start_below_the_root_and_find_what_brute_force_finds() {
    // The leaves of the triangles near one point (one limb's worth): the marked tree
    // narrows to one subtree, and searches start at its top.
    let mut rng = XorShift(0x5851_F42D_4C95_7F2D);
    let set = soup(&mut rng, 3000);
    let plan = set.topology_plan();
    let bvh = set.bvh.as_ref().unwrap();
    let mut marked = BitSet::default();
    marked.reset(bvh.nodes.len());
    let mut in_leaf = vec![false; set.len()];
    let centre = Vec3A::new(0.6, 0.6, 0.6);
    for (slot, &leaf) in plan.leaf_of_slot().iter().enumerate() {
        let t = &set.tris[slot];
        if ((t.v0 + t.v1 + t.v2) / 3.0 - centre).length() > 0.25 {
            continue;
        }
        let node = &bvh.nodes[leaf as usize];
        for k in node.first_index..node.first_index + node.prim_count {
            in_leaf[k as usize] = true;
        }
        let mut i = leaf;
        loop {
            marked.insert(i);
            if i == 0 {
                break;
            }
            i = plan.parent()[i as usize];
        }
    }
    let tree = set.marked_tree(&marked);
    assert!(
        tree.start() != 0,
        "one cluster's leaves branch below the root"
    );
    assert!(marked.contains(tree.start() as usize));
    let mask: PartMask = [2u16, 4].into_iter().collect();
    let (mut hits, mut any) = (0, 0);
    for (r, (o, d)) in rays(&mut rng, 4000).into_iter().enumerate() {
        // Rays through the cluster, and the rest.
        let d = if r % 2 == 0 {
            (centre - o).normalize()
        } else {
            d
        };
        let got = set.closest_hit_marked_along(tree, obvhs::ray::Ray::new(o, d, 0.0, 5.0));
        let want = brute_closest(&set, &in_leaf, o, d, 5.0);
        assert_eq!(got.map_or(f32::INFINITY, |h| h.0), want, "ray {o} → {d}");
        hits += got.is_some() as usize;
        let of_mask: Vec<bool> = (0..set.len())
            .map(|k| in_leaf[k] && mask.contains(set.part[k]))
            .collect();
        let ray = obvhs::ray::Ray::new(o, d, 0.0, f32::INFINITY);
        let node_parts = set.node_parts();
        let got_any = set.hits_any_in_marked_along(tree, &node_parts, &ray, &mask);
        let want_any = brute_closest(&set, &of_mask, o, d, f32::INFINITY).is_finite();
        assert_eq!(got_any, want_any, "ray {o} → {d}: any hit in the mask");
        any += got_any as usize;
        let segment = obvhs::ray::Ray::new(o, d, 0.0, 4.0);
        assert_eq!(
            set.occluded_marked_along(tree, &segment),
            brute_closest(&set, &in_leaf, o, d, 4.0).is_finite(),
            "ray {o} → {d}: occluded"
        );
    }
    assert!(hits > 300 && any > 100, "{hits} hits, {any} in the mask");
}
