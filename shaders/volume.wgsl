// Volume ray marching for hsne-volume. The mesh is the volume's box drawn with its back
// faces; each fragment casts the ray from the camera through it, clips it to the box and
// marches it. First version: maximum intensity projection of one channel.

#import bevy_pbr::forward_io::VertexOutput
#import bevy_pbr::mesh_view_bindings::view

struct VolumeParams {
    box_min: vec4<f32>,
    box_max: vec4<f32>,
    // x: step (world units), y: maximum steps, z: display gain
    march: vec4<f32>,
}

@group(#{MATERIAL_BIND_GROUP}) @binding(0) var<uniform> params: VolumeParams;
@group(#{MATERIAL_BIND_GROUP}) @binding(1) var channel_texture: texture_3d<f32>;
@group(#{MATERIAL_BIND_GROUP}) @binding(2) var channel_sampler: sampler;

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

@fragment
fn fragment(in: VertexOutput) -> @location(0) vec4<f32> {
    let eye = view.world_position;
    let dir = normalize(in.world_position.xyz - eye);
    let lo = params.box_min.xyz;
    let hi = params.box_max.xyz;
    // Slab test; division by a zero component gives ±inf, which the min/max handle.
    let inv = 1.0 / dir;
    let t0 = (lo - eye) * inv;
    let t1 = (hi - eye) * inv;
    let tnear = max(max(min(t0.x, t1.x), min(t0.y, t1.y)), max(min(t0.z, t1.z), 0.0));
    let tfar = min(min(max(t0.x, t1.x), max(t0.y, t1.y)), max(t0.z, t1.z));
    if tfar <= tnear {
        discard;
    }
    let step = params.march.x;
    let steps = min(u32(ceil((tfar - tnear) / step)), u32(params.march.y));
    var peak = 0.0;
    for (var i = 0u; i < steps; i++) {
        let p = eye + dir * (tnear + (f32(i) + 0.5) * step);
        let uvw = (p - lo) / (hi - lo);
        peak = max(peak, textureSampleLevel(channel_texture, channel_sampler, uvw, 0.0).r);
    }
    let v = clamp(peak * params.march.z, 0.0, 1.0);
    let alpha = smoothstep(0.02, 0.35, v);
    return vec4<f32>(ramp(v) * alpha, alpha);
}
