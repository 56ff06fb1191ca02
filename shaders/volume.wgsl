// Volume ray marching for hsne-volume, the GPU twin of src/render/cpu.rs (read its module
// documentation for the geometry; every step below mirrors it so that the two images agree).
//
// The mesh is the volume's box, spanning world 0..dims·spacing, drawn with its back faces; each
// fragment casts the ray from the eye through it. Rays are marched in voxel coordinates
// (voxel i's centre at i, box [-0.5, dims - 0.5]) with step Δs, samples at segment midpoints,
// clamp-to-edge trilinear reconstruction, post-classification and front-to-back compositing
// with early termination. Shader defs pick the renderer:
//   MODE_FULL      all D attributes interpolated, the sample's landmark found by the cell
//                  search (corner candidates + best-first search on the landmark graph), that
//                  landmark's RGBA;
//   CELL_EXACT     (with MODE_FULL) the sample's landmark found by scanning its cell's
//                  cell-exact candidate set instead (src/mapping/cell_exact.rs: the set holds
//                  the exact nearest landmark of every sample of the cell), and the cells
//                  whose sets hold no visible landmark skipped;
//   MODE_POSITION  the voxels' 2D embedding positions interpolated, the TF raster looked up
//                  (nearest texel, transparent outside);
//   neither        maximum intensity of one channel (the preview).
// CHANNELS (D), BEAM (the search's list length) and GRAPH_K (neighbours per landmark) are
// shader defs, so every loop over channels, list entries or neighbours has a constant trip
// count and the compiler unrolls it. That is needed, not only fast: llvmpipe (lavapipe, the
// CI's software Vulkan) stops an invocation's loops after 65,535 iterations counted over all
// loops together (gallivm's LP_MAX_TGSI_LOOP_ITERATIONS), which cut full-data rays short
// while the inner loops ran on run-time bounds; unrolled loops are not counted.
// All data lives in f32/u32 storage buffers or, for full mode's attribute rows, in an RGBA32F
// texture read texel by texel (textureLoad), and is interpolated by hand, not by texture
// filtering: hardware filtering weights have 8 bits of sub-texel precision on lavapipe (and
// Rgba16Float holds 11-bit mantissas), which would move samples across Voronoi boundaries and
// break the cell search's exactness at voxel centres.

#import bevy_pbr::forward_io::VertexOutput
#import bevy_pbr::mesh_view_bindings::view

struct VolumeParams {
    // x, y, z: voxels per axis; w: channels D
    dims: vec4<u32>,
    // xyz: voxel size in world units; w: step Δs in voxels
    spacing: vec4<f32>,
    // x: early termination (≥ 1 never stops a ray), y: display gain of the channel preview,
    // z: step factor of progressive refinement (≤ 1: the full step, src/app/refine.rs),
    // w: 1 when position mode or cell-exact full mode skips the cells that `occupancy` leaves
    // unset
    march: vec4<f32>,
    // rgb: background in display values (what the CPU renderer composites over)
    background: vec4<f32>,
    // x: landmarks L, y: graph neighbours k, z: flags (1 uniform shortcut, 2 previous sample's
    // landmark, 4 cell-centre landmark), w: most list expansions per search
    search: vec4<u32>,
    // TF raster bounds: min x, min y, max x, max y
    raster_bounds: vec4<f32>,
    // TF raster texels: width, height
    raster_size: vec4<u32>,
    // xyz: lowest corner of the foreground's box in voxel coordinates (masked volumes)
    foreground_lo: vec4<f32>,
    // xyz: highest corner of it
    foreground_hi: vec4<f32>,
    // xyz: lowest corner of the clip box in voxel coordinates; w: 1 when a clip box is set
    clip_lo: vec4<f32>,
    // xyz: highest corner of it
    clip_hi: vec4<f32>,
}

@group(#{MATERIAL_BIND_GROUP}) @binding(0) var<uniform> params: VolumeParams;

#ifdef MODE_POSITION
// Per-voxel 2D positions (voxel i = x + X·(y + Y·z)).
@group(#{MATERIAL_BIND_GROUP}) @binding(1) var<storage, read> voxel_data: array<vec2<f32>>;
// The TF raster, opacity step-corrected and premultiplied, row-major from the smallest y.
@group(#{MATERIAL_BIND_GROUP}) @binding(3) var<storage, read> colour_table: array<vec4<f32>>;
#else
// Full mode: N × D attributes, voxel-major; preview: one channel scaled to [0, 1].
@group(#{MATERIAL_BIND_GROUP}) @binding(1) var<storage, read> voxel_data: array<f32>;
#endif

#ifdef MODE_FULL
// Per voxel: (nearest landmark, nearest landmark of the cell whose lowest corner it is).
@group(#{MATERIAL_BIND_GROUP}) @binding(2) var<storage, read> voxel_ids: array<vec2<u32>>;
// Per landmark: RGBA, opacity step-corrected and premultiplied.
@group(#{MATERIAL_BIND_GROUP}) @binding(3) var<storage, read> colour_table: array<vec4<f32>>;
// L × D landmark attribute rows.
@group(#{MATERIAL_BIND_GROUP}) @binding(4) var<storage, read> landmark_rows: array<f32>;
// L × k neighbour lists of the search graph.
@group(#{MATERIAL_BIND_GROUP}) @binding(5) var<storage, read> landmark_graph: array<u32>;
// Attribute row r's channels 4g..4g+3 in texel r·G + g, G = ⌈D/4⌉, laid out row by row and
// layer by layer (src/app/material/row_texels.rs): a texture is limited per side only, where a
// storage binding of N × D f32 would outgrow the device's binding limit.
@group(#{MATERIAL_BIND_GROUP}) @binding(8) var attribute_texels: texture_3d<f32>;
#endif

// One bit per grid cell (its lowest corner's voxel), 32 a word, read when march.w is 1: set
// where a sample can take a colour. Position mode: a texel of non-zero opacity
// (render::skip::Occupancy); cell-exact full mode: a visible landmark in the cell's set
// (FlatCellSets::showing_words).
@group(#{MATERIAL_BIND_GROUP}) @binding(7) var<storage, read> occupancy: array<u32>;

#ifdef CELL_EXACT
// Per grid cell its candidate set's first entry in `set_ids`, then one past the last's
// (FlatCellSets): each set holds the exact nearest landmark of every sample of its cell.
@group(#{MATERIAL_BIND_GROUP}) @binding(9) var<storage, read> set_offsets: array<u32>;
// The sets' landmarks, ascending within each set, four a texel (entry i: lane i mod 4 of
// texel i / 4, laid out as attribute_texels; row_texels::id_texels): as a storage buffer
// they outgrow the binding limit first.
@group(#{MATERIAL_BIND_GROUP}) @binding(10) var set_ids: texture_3d<u32>;
#endif

#ifdef MASKED
// Per grid voxel: its attribute row, NO_ID outside the mask (Foreground::row_table).
@group(#{MATERIAL_BIND_GROUP}) @binding(6) var<storage, read> voxel_rows: array<u32>;
#endif

const NO_ID: u32 = 0xffffffffu;

// The eight voxels around a sample and their trilinear weights (VoxelGrid::context):
// corner c has bit 0 = +x, bit 1 = +y, bit 2 = +z. `corners` index the attribute rows
// (voxel_data, attribute_texels), `voxels` the grid (voxel_ids); they differ only in a masked
// volume.
struct Cell {
    corners: array<u32, 8>,
    voxels: array<u32, 8>,
    weights: array<f32, 8>,
    // Bit c set: corner c is the voxel nearest to the sample (VoxelGrid::nearest_voxel).
    nearest: u32,
}

// Lower corner index and fraction along one axis, clamp-to-edge; an axis one voxel thick has
// both corners on its one voxel.
fn axis_cell(x: f32, n: u32) -> vec2<f32> {
    if n <= 1u {
        return vec2<f32>(0.0, 0.0);
    }
    let hi = n - 1u;
    let c = clamp(x, 0.0, f32(hi));
    let i = min(u32(c), hi - 1u);
    return vec2<f32>(f32(i), c - f32(i));
}

fn cell_at(p: vec3<f32>) -> Cell {
    let dims = params.dims.xyz;
    let ax = axis_cell(p.x, dims.x);
    let ay = axis_cell(p.y, dims.y);
    let az = axis_cell(p.z, dims.z);
    let strides = vec3<u32>(1u, dims.x, dims.x * dims.y);
    let off = select(vec3<u32>(0u), strides, dims > vec3<u32>(1u));
    let base = u32(ax.x) * strides.x + u32(ay.x) * strides.y + u32(az.x) * strides.z;
    let wx = array<f32, 2>(1.0 - ax.y, ax.y);
    let wy = array<f32, 2>(1.0 - ay.y, ay.y);
    let wz = array<f32, 2>(1.0 - az.y, az.y);
    var cell: Cell;
    for (var c = 0u; c < 8u; c++) {
        let bx = c & 1u;
        let by = (c >> 1u) & 1u;
        let bz = (c >> 2u) & 1u;
        cell.corners[c] = base + bx * off.x + by * off.y + bz * off.z;
        cell.voxels[c] = cell.corners[c];
        cell.weights[c] = wx[bx] * wy[by] * wz[bz];
    }
    // The nearest voxel rounds each axis half up, as the CPU's nearest_voxel does.
    cell.nearest = u32(ax.y >= 0.5) | (u32(ay.y >= 0.5) << 1u) | (u32(az.y >= 0.5) << 2u);
    return cell;
}

#ifdef MASKED
// SampleGrid::context: false when the sample's nearest voxel is outside the mask (empty
// space); else the corners become rows, outside corners weight 0 on the nearest voxel's row,
// the other weights renormalised.
fn mask_cell(cell: ptr<function, Cell>) -> bool {
    let nearest = voxel_rows[(*cell).voxels[(*cell).nearest]];
    if nearest == NO_ID {
        return false;
    }
    var total = 0.0;
    for (var c = 0u; c < 8u; c++) {
        let r = voxel_rows[(*cell).voxels[c]];
        if r == NO_ID {
            (*cell).corners[c] = nearest;
            (*cell).weights[c] = 0.0;
        } else {
            (*cell).corners[c] = r;
            total += (*cell).weights[c];
        }
    }
    if total > 0.0 && total != 1.0 {
        for (var c = 0u; c < 8u; c++) {
            (*cell).weights[c] = (*cell).weights[c] / total;
        }
    }
    return true;
}
#endif

// sRGB display value → linear, so that the sRGB render target stores the display value the
// CPU renderer writes.
fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let lo = c / 12.92;
    let hi = pow((c + 0.055) / 1.055, vec3<f32>(2.4));
    return select(hi, lo, c <= vec3<f32>(0.04045));
}

#ifdef MODE_FULL
// The interpolated sample, and the search's candidate list (ascending by (distance, id)).
var<private> sample_attrs: array<f32, #{CHANNELS}>;
var<private> pool_d: array<f32, #{BEAM}>;
var<private> pool_id: array<u32, #{BEAM}>;
var<private> pool_done: array<bool, #{BEAM}>;
var<private> pool_len: u32;
// The current sample's cell, shared by the search functions.
var<private> cur: Cell;

const TEXELS_PER_ROW: u32 = (#{CHANNELS}u + 3u) / 4u;

// Adds w times the corner's attribute row, channel by channel in the CPU's order.
fn add_corner(w: f32, corner: u32) {
    if w != 0.0 {
        let size = textureDimensions(attribute_texels);
        let first = corner * TEXELS_PER_ROW;
        for (var g = 0u; g < TEXELS_PER_ROW; g++) {
            let t = first + g;
            let at = vec3<u32>(t % size.x, (t / size.x) % size.y, t / (size.x * size.y));
            let texel = textureLoad(attribute_texels, at, 0);
            for (var lane = 0u; lane < 4u; lane++) {
                let ch = g * 4u + lane;
                if ch < #{CHANNELS}u {
                    sample_attrs[ch] += w * texel[lane];
                }
            }
        }
    }
}

fn interpolate_sample() {
    for (var ch = 0u; ch < #{CHANNELS}u; ch++) {
        sample_attrs[ch] = 0.0;
    }
    // Corners in order, as the CPU adds them.
    for (var c = 0u; c < 8u; c++) {
        add_corner(cur.weights[c], cur.corners[c]);
    }
}

// Squared distance to landmark l with the CPU's arithmetic (sq_dist): channel c accumulates
// into partial sum c mod 8, the sums combined in a fixed tree.
fn landmark_distance(l: u32) -> f32 {
    var acc = array<f32, 8>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let at = l * #{CHANNELS}u;
    for (var ch = 0u; ch < #{CHANNELS}u; ch++) {
        let x = landmark_rows[at + ch] - sample_attrs[ch];
        acc[ch & 7u] += x * x;
    }
    return ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
}

fn before(da: f32, ia: u32, db: f32, ib: u32) -> bool {
    return da < db || (da == db && ia < ib);
}

fn in_pool(id: u32) -> bool {
    var found = false;
    for (var j = 0u; j < #{BEAM}u; j++) {
        found = found || (j < pool_len && pool_id[j] == id);
    }
    return found;
}

// Measures `id` and offers it to the list (Pool::offer). The CPU skips landmarks measured
// earlier in the search; here only those still in the list are skipped. The result is the
// same: a landmark that left the list, or was refused, was no better than the list's last
// entry, which only improves, so it is refused again.
fn offer(id: u32) {
    if in_pool(id) {
        return;
    }
    let d = landmark_distance(id);
    let cap = #{BEAM}u;
    if pool_len == cap && !before(d, id, pool_d[cap - 1u], pool_id[cap - 1u]) {
        return;
    }
    // Its place: the number of entries ahead of it.
    var at = 0u;
    for (var j = 0u; j < #{BEAM}u; j++) {
        if j < pool_len && before(pool_d[j], pool_id[j], d, id) {
            at += 1u;
        }
    }
    // Shift the entries behind it one place back, from the end (the last falls off a full
    // list).
    for (var s = 1u; s < #{BEAM}u; s++) {
        let j = cap - s;
        if j > at && j <= pool_len {
            pool_d[j] = pool_d[j - 1u];
            pool_id[j] = pool_id[j - 1u];
            pool_done[j] = pool_done[j - 1u];
        }
    }
    pool_d[at] = d;
    pool_id[at] = id;
    pool_done[at] = false;
    pool_len = min(pool_len + 1u, cap);
}

// The one nearest landmark shared by every corner of non-zero weight, or NO_ID.
fn uniform_landmark() -> u32 {
    var id = NO_ID;
    for (var c = 0u; c < 8u; c++) {
        if cur.weights[c] > 0.0 {
            let n = voxel_ids[cur.voxels[c]].x;
            if id == NO_ID {
                id = n;
            } else if id != n {
                return NO_ID;
            }
        }
    }
    return id;
}

#ifdef CELL_EXACT
// The best of the set entries scanned so far (exact_search).
var<private> best_d: f32;
var<private> best_id: u32;

// Entry `at` of the sets' table.
fn set_entry(at: u32) -> u32 {
    let size = textureDimensions(set_ids);
    let t = at >> 2u;
    let texel = textureLoad(set_ids, vec3<u32>(t % size.x, (t / size.x) % size.y, t / (size.x * size.y)), 0);
    return texel[at & 3u];
}

// Entry `at` of the sets' table, if before `end`, against the best so far.
fn consider(at: u32, end: u32) {
    if at < end {
        let l = set_entry(at);
        let dl = landmark_distance(l);
        // The first finite distance (≤ f32::MAX; NaN fails), then strictly smaller ones: the
        // CPU's scan from +∞ with `<`, without an infinity constant.
        if (best_id == NO_ID && dl <= 0x1.fffffep+127f) || (best_id != NO_ID && dl < best_d) {
            best_d = dl;
            best_id = l;
        }
    }
}

// CellExactBackend::best: the cell's set scanned in ascending landmark order, a strictly
// smaller distance winning (the exact backend's rule: the lower index keeps a tie, and when
// every distance overflows the answer is landmark 0). Sixteen entries a round, written out:
// llvmpipe counts every loop iteration of an invocation against its limit (see the header),
// and a loop of constant trip count is not reliably unrolled once its body is this large.
fn exact_search(cell_id: u32) -> u32 {
    let first = set_offsets[cell_id];
    let end = set_offsets[cell_id + 1u];
    if end == first + 1u {
        return set_entry(first);
    }
    interpolate_sample();
    best_d = 0.0;
    best_id = NO_ID;
    for (var at = first; at < end; at += 16u) {
        consider(at, end);
        consider(at + 1u, end);
        consider(at + 2u, end);
        consider(at + 3u, end);
        consider(at + 4u, end);
        consider(at + 5u, end);
        consider(at + 6u, end);
        consider(at + 7u, end);
        consider(at + 8u, end);
        consider(at + 9u, end);
        consider(at + 10u, end);
        consider(at + 11u, end);
        consider(at + 12u, end);
        consider(at + 13u, end);
        consider(at + 14u, end);
        consider(at + 15u, end);
    }
    return select(best_id, 0u, best_id == NO_ID);
}
#endif

// CellBackend::search: candidates, then best-first search on the landmark graph.
fn cell_search(previous: u32) -> u32 {
    let flags = params.search.z;
    if (flags & 1u) != 0u {
        let u = uniform_landmark();
        if u != NO_ID {
            return u;
        }
    }
    interpolate_sample();
    pool_len = 0u;
    for (var c = 0u; c < 8u; c++) {
        offer(voxel_ids[cur.voxels[c]].x);
    }
    if (flags & 4u) != 0u {
        offer(voxel_ids[cur.voxels[0]].y);
    }
    if (flags & 2u) != 0u && previous < params.search.x {
        offer(previous);
    }
    // Expand the best unexpanded entry until all are expanded; a fixed cap bounds the loop
    // (the CPU search has none; the cap is far above what a search takes).
    for (var expansion = 0u; expansion < params.search.w; expansion++) {
        var at = NO_ID;
        for (var j = 0u; j < #{BEAM}u; j++) {
            if at == NO_ID && j < pool_len && !pool_done[j] {
                at = j;
            }
        }
        if at == NO_ID {
            break;
        }
        pool_done[at] = true;
        let first = pool_id[at] * #{GRAPH_K}u;
        for (var n = 0u; n < #{GRAPH_K}u; n++) {
            offer(landmark_graph[first + n]);
        }
    }
    return pool_id[0];
}
#endif

#ifdef MODE_POSITION
// Nearest-texel raster lookup (TfRaster::taps with RasterFilter::Nearest).
fn raster_colour(e: vec2<f32>) -> vec4<f32> {
    let lo = params.raster_bounds.xy;
    let hi = params.raster_bounds.zw;
    // Bounds::snap: within 64 ε · max(|lo|, |hi|) of the box a point is on its edge (the
    // extreme landmarks lie on it); NaN fails both tests, as on the CPU.
    let slack = 64.0 * 1.1920929e-7 * max(abs(lo), abs(hi));
    if !(all(e >= lo - slack) && all(e <= hi + slack)) {
        return vec4<f32>(0.0);
    }
    let size = params.raster_size.xy;
    let uv = (clamp(e, lo, hi) - lo) / (hi - lo) * vec2<f32>(size);
    let i = min(u32(uv.x), size.x - 1u);
    let j = min(u32(uv.y), size.y - 1u);
    return colour_table[j * size.x + i];
}
#endif

// A premultiplied colour whose opacity was corrected for the step, corrected again for
// `factor` times that step: α' = 1 − (1 − α)^factor, the colour scaled with it. Factor 1
// returns the colour as it is, so full-step frames equal the CPU renderer's.
fn coarsened(c: vec4<f32>, factor: f32) -> vec4<f32> {
    if factor == 1.0 || c.a <= 0.0 {
        return c;
    }
    let a = 1.0 - pow(max(1.0 - c.a, 0.0), factor);
    return c * (a / c.a);
}

#ifndef MODE_FULL
#ifndef MODE_POSITION
// A perceptually ordered ramp from dark violet through orange to pale yellow.
fn ramp(v: f32) -> vec3<f32> {
    let c0 = vec3<f32>(0.05, 0.02, 0.20);
    let c1 = vec3<f32>(0.75, 0.20, 0.35);
    let c2 = vec3<f32>(0.98, 0.60, 0.10);
    let c3 = vec3<f32>(0.99, 0.98, 0.75);
    if v < 0.33 {
        return mix(c0, c1, v / 0.33);
    } else if v < 0.66 {
        return mix(c1, c2, (v - 0.33) / 0.33);
    }
    return mix(c2, c3, (v - 0.66) / 0.34);
}
#endif
#endif

@fragment
fn fragment(in: VertexOutput) -> @location(0) vec4<f32> {
    let bg = params.background.rgb;
    // World → voxel coordinates; the direction is renormalised there so that arc length is
    // measured in voxels.
    let spacing = params.spacing.xyz;
    let eye = view.world_position;
    let o = eye / spacing - vec3<f32>(0.5);
    let d = normalize(normalize(in.world_position.xyz - eye) / spacing);
    // Ray–box test in voxel coordinates (Grid::intersect), from t = 0 on.
    var t0 = 0.0;
    var t1 = 3.0e38;
    for (var a = 0u; a < 3u; a++) {
        let lo = -0.5;
        let hi = f32(params.dims[a]) - 0.5;
        if d[a] == 0.0 {
            if o[a] < lo || o[a] > hi {
                t1 = -1.0;
            }
            continue;
        }
        let inv = 1.0 / d[a];
        let ta = (lo - o[a]) * inv;
        let tb = (hi - o[a]) * inv;
        t0 = max(t0, min(ta, tb));
        t1 = min(t1, max(ta, tb));
    }
    var acc = vec4<f32>(0.0);
    if t0 < t1 {
        // A coarse frame (camera moving) takes `coarse` times the step; its colours' opacity
        // is corrected for it below.
        let coarse = max(params.march.z, 1.0);
        let ds = params.spacing.w * coarse;
        // At most 2^24 samples, as on the CPU (render::cpu::MAX_SAMPLES_PER_RAY): below that
        // f32(k) is exact, so t advances without drift; the CPU refuses steps that need more.
        var n = u32(min(max(ceil((t1 - t0) / ds - 0.5), 0.0), 16777216.0));
        var k0 = 0u;
#ifdef MASKED
        // Grid::sample_range: only the samples that may lie in the foreground's box, one of
        // margin each side.
        var f0 = 0.0;
        var f1 = 3.0e38;
        for (var a = 0u; a < 3u; a++) {
            let lo = params.foreground_lo[a];
            let hi = params.foreground_hi[a];
            if d[a] == 0.0 {
                if o[a] < lo || o[a] > hi {
                    f1 = -1.0;
                }
                continue;
            }
            let inv = 1.0 / d[a];
            let ta = (lo - o[a]) * inv;
            let tb = (hi - o[a]) * inv;
            f0 = max(f0, min(ta, tb));
            f1 = min(f1, max(ta, tb));
        }
        if f0 < f1 {
            let s0 = max((f0 - t0) / ds - 0.5, 0.0);
            let s1 = max((f1 - t0) / ds - 0.5, 0.0);
            k0 = min(u32(max(floor(s0) - 1.0, 0.0)), n);
            n = max(min(u32(min(ceil(s1) + 1.0, 16777216.0)), n), k0);
        } else {
            n = 0u;
        }
#endif
        if params.clip_lo.w > 0.5 {
            // ClipBox::sample_range: the samples whose positions lie in the clip box.
            var c0 = 0.0;
            var c1 = 3.0e38;
            for (var a = 0u; a < 3u; a++) {
                let lo = params.clip_lo[a];
                let hi = params.clip_hi[a];
                if d[a] == 0.0 {
                    if o[a] < lo || o[a] > hi {
                        c1 = -1.0;
                    }
                    continue;
                }
                let inv = 1.0 / d[a];
                let ta = (lo - o[a]) * inv;
                let tb = (hi - o[a]) * inv;
                c0 = max(c0, min(ta, tb));
                c1 = min(c1, max(ta, tb));
            }
            if c0 < c1 {
                let kc0 = min(max(ceil((c0 - t0) / ds - 0.5), 0.0), 16777216.0);
                let kc1 = min(max(floor((c1 - t0) / ds - 0.5) + 1.0, 0.0), 16777216.0);
                k0 = max(k0, u32(kc0));
                n = max(min(n, u32(kc1)), k0);
            } else {
                n = 0u;
            }
        }
        let tau = params.march.x;
#ifdef MODE_FULL
        var previous = NO_ID;
#endif
#ifndef MODE_FULL
#ifndef MODE_POSITION
        var peak = 0.0;
#endif
#endif
        for (var k = k0; k < n; k++) {
            let t = t0 + (f32(k) + 0.5) * ds;
            var cell = cell_at(o + d * t);
#ifdef MASKED
            if !mask_cell(&cell) {
                continue;
            }
#endif
#ifdef MODE_FULL
            cur = cell;
#ifdef CELL_EXACT
            // Empty-space skipping: no landmark of the cell's set shows, and each sample's
            // nearest landmark is in it.
            let cell_id = cell.voxels[0];
            if params.march.w > 0.5
                && ((occupancy[cell_id >> 5u] >> (cell_id & 31u)) & 1u) == 0u {
                continue;
            }
            let id = exact_search(cell_id);
#else
            let id = cell_search(previous);
            previous = id;
#endif
            let tf_colour = colour_table[id];
#else
#ifdef MODE_POSITION
            // Empty-space skipping: no sample of this cell can take a visible texel, and a
            // transparent sample adds nothing.
            let id = cell.voxels[0];
            if params.march.w > 0.5 && ((occupancy[id >> 5u] >> (id & 31u)) & 1u) == 0u {
                continue;
            }
            var e = vec2<f32>(0.0);
            for (var j = 0u; j < 8u; j++) {
                e += cell.weights[j] * voxel_data[cell.corners[j]];
            }
            let tf_colour = raster_colour(e);
#else
            var v = 0.0;
            for (var j = 0u; j < 8u; j++) {
                v += cell.weights[j] * voxel_data[cell.corners[j]];
            }
            peak = max(peak, v);
            let c = vec4<f32>(0.0);
#endif
#endif
#ifdef MODE_FULL
            let c = coarsened(tf_colour, coarse);
#endif
#ifdef MODE_POSITION
            let c = coarsened(tf_colour, coarse);
#endif
            let rest = 1.0 - acc.a;
            acc += rest * c;
            if tau < 1.0 && acc.a >= tau {
                break;
            }
        }
#ifndef MODE_FULL
#ifndef MODE_POSITION
        let v = clamp(peak * params.march.y, 0.0, 1.0);
        let alpha = smoothstep(0.02, 0.35, v);
        acc = vec4<f32>(ramp(v) * alpha, alpha);
#endif
#endif
    }
    // Composite over the background in display values, as the CPU renderer does, and write
    // an opaque pixel.
    let display = clamp(acc.rgb + (1.0 - acc.a) * bg, vec3<f32>(0.0), vec3<f32>(1.0));
    return vec4<f32>(srgb_to_linear(display), 1.0);
}
