#version 430
// First surface along each ray over a 2.5-D height field (uhi_sim.thermal.raytrace): a 2-D DDA over
// the grid's cells (Amanatides & Woo 1987) with the ray's height compared against each cell's columns
// where the ray enters and leaves it. Columns: the DSM's [u_base, h] (flat-topped; h < u_base = no
// surface) and the canopy's [lo, hi] (lo > hi = none). Coordinates are recentred [m], grid u east and
// v south in cells. The NumPy function trace_reference in raytrace.py is this shader step for step;
// keep the two the same.
layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Cells { vec4 cells[]; };      // (h, canopy lo, canopy hi, 0)
layout(std430, binding = 1) readonly buffer Origins { vec4 origins[]; };  // xyz, w: start-cell ceiling
layout(std430, binding = 2) readonly buffer Dirs { vec4 dirs[]; };        // xyz unit
layout(std430, binding = 3) readonly buffer Pairs { uint pairs[]; };      // u_list: the rays to trace
layout(std430, binding = 5) writeonly buffer Hits { ivec4 hits[]; };     // kind, cell, side, bits of t
layout(std430, binding = 6) readonly buffer BlockTop { float block_top[]; };  // per block, row-major

uniform ivec2 u_grid;     // cols, rows
uniform vec2 u_corner;    // recentred (x, y) of the north-west corner [m]
uniform float u_cell;     // [m]
uniform float u_base;     // bottom of every DSM column [m]
uniform float u_top;      // highest surface [m]
uniform uint u_n;         // rays in this dispatch
uniform uint u_first;     // index of its first ray
uniform uint u_k;         // directions per origin (ray = origin * u_k + direction); 0: paired rays
uniform int u_list;       // 1: ray = pairs[gid] (the pairs a receiver faces), else u_first + gid
uniform int u_canopy;     // 1: the canopy stops rays
uniform int u_block;      // cells per block side (BLOCK in raytrace.py)
uniform int u_block_cols; // blocks per row

const float BIG = 1e30;
const int SKY = 0, DSM = 1, CANOPY = 2, OUTSIDE = 3;
const int TOP = 0, WEST = 1, EAST = 2, NORTH = 3, SOUTH = 4;

void main() {
    uint gid = gl_GlobalInvocationID.x;
    if (gid >= u_n) return;
    uint ray = u_list != 0 ? pairs[gid] : u_first + gid;
    uint oi = ray, di = ray;
    if (u_k > 0u) {
        oi = ray / u_k;
        di = ray - oi * u_k;
    }
    vec4 o4 = origins[oi];
    vec3 o = o4.xyz;
    vec3 d = dirs[di].xyz;
    int cols = u_grid.x, rows = u_grid.y;
    vec2 g = vec2(o.x - u_corner.x, u_corner.y - o.y) / u_cell;
    vec2 dg = vec2(d.x, -d.y) / u_cell;
    int leave = d.z < 0.0 ? OUTSIDE : SKY;

    // where the ray enters the grid's rectangle [0, cols] x [0, rows]
    float t = 0.0, t1 = BIG;
    int entry = -1;
    for (int a = 0; a < 2; ++a) {
        float lim = float(a == 0 ? cols : rows);
        if (abs(dg[a]) < 1e-12) {
            if (g[a] < 0.0 || g[a] > lim) t1 = -1.0;
        } else {
            float ta = -g[a] / dg[a], tb = (lim - g[a]) / dg[a];
            if (ta > tb) { float s = ta; ta = tb; tb = s; }
            if (ta > t) {
                t = ta;
                entry = a == 0 ? (dg.x > 0.0 ? WEST : EAST) : (dg.y > 0.0 ? NORTH : SOUTH);
            }
            t1 = min(t1, tb);
        }
    }
    if (t >= t1) {
        hits[gid] = ivec4(leave, -1, -1, floatBitsToInt(t));
        return;
    }
    vec2 p = g + t * dg;
    int c = clamp(int(floor(p.x)), 0, cols - 1), r = clamp(int(floor(p.y)), 0, rows - 1);
    int sc = dg.x > 0.0 ? 1 : -1, sr = dg.y > 0.0 ? 1 : -1;
    bool fx = abs(dg.x) >= 1e-12, fy = abs(dg.y) >= 1e-12;
    float tdx = fx ? 1.0 / abs(dg.x) : BIG, tdy = fy ? 1.0 / abs(dg.y) : BIG;
    float tmx = fx ? (float(dg.x > 0.0 ? c + 1 : c) - g.x) / dg.x : BIG;
    float tmy = fy ? (float(dg.y > 0.0 ? r + 1 : r) - g.y) / dg.y : BIG;
    bool first = entry < 0;
    int checked = -1;  // the last block tested for a skip

    for (int i = 0; i < cols + rows + 2; ++i) {
        int bc = c / u_block, br = r / u_block, blk = br * u_block_cols + bc;
        if (blk != checked) {
            checked = blk;
            // where the ray leaves the block (or the grid)
            int ex = dg.x > 0.0 ? min((bc + 1) * u_block, cols) : bc * u_block;
            int ey = dg.y > 0.0 ? min((br + 1) * u_block, rows) : br * u_block;
            float tbx = fx ? (float(ex) - g.x) / dg.x : BIG, tby = fy ? (float(ey) - g.y) / dg.y : BIG;
            float tb = min(tbx, tby);
            if (min(o.z + t * d.z, o.z + tb * d.z) > block_top[blk] && tb < BIG) {
                t = tb;
                first = false;
                vec2 q = g + t * dg;
                if (tbx < tby) {
                    c = dg.x > 0.0 ? ex : ex - 1;
                    r = clamp(int(floor(q.y)), br * u_block, min((br + 1) * u_block, rows) - 1);
                    entry = sc > 0 ? WEST : EAST;
                } else {
                    r = dg.y > 0.0 ? ey : ey - 1;
                    c = clamp(int(floor(q.x)), bc * u_block, min((bc + 1) * u_block, cols) - 1);
                    entry = sr > 0 ? NORTH : SOUTH;
                }
                if (c < 0 || c >= cols || r < 0 || r >= rows) break;
                tmx = fx ? (float(dg.x > 0.0 ? c + 1 : c) - g.x) / dg.x : BIG;
                tmy = fy ? (float(dg.y > 0.0 ? r + 1 : r) - g.y) / dg.y : BIG;
                continue;
            }
        }
        float tout = min(tmx, tmy);
        float zin = o.z + t * d.z, zout = o.z + tout * d.z;
        if (d.z >= 0.0 ? zin > u_top : zin < u_base) break;
        int idx = r * cols + c;
        vec4 col = cells[idx];
        float th = BIG;
        int side = -1;
        float h = first ? min(col.x, o4.w) : col.x;
        if (h >= u_base) {
            if (first) {
                if (min(zin, zout) <= h) { th = zin <= h ? t : (h - o.z) / d.z; side = TOP; }
            } else if (zin <= h) {
                th = t; side = entry;
            } else if (zout <= h) {
                th = (h - o.z) / d.z; side = TOP;
            }
        }
        if (u_canopy != 0 && col.y <= col.z && max(zin, zout) >= col.y && min(zin, zout) <= col.z) {
            float tc = (zin >= col.y && zin <= col.z) ? t : (d.z > 0.0 ? (col.y - o.z) / d.z : (col.z - o.z) / d.z);
            if (tc < th) {
                hits[gid] = ivec4(CANOPY, idx, -1, floatBitsToInt(tc));
                return;
            }
        }
        if (side >= 0) {
            hits[gid] = ivec4(DSM, idx, side, floatBitsToInt(th));
            return;
        }
        if (tmx < tmy) {
            c += sc; t = tmx; tmx += tdx; entry = sc > 0 ? WEST : EAST;
        } else {
            r += sr; t = tmy; tmy += tdy; entry = sr > 0 ? NORTH : SOUTH;
        }
        first = false;
        if (c < 0 || c >= cols || r < 0 || r >= rows) break;
    }
    hits[gid] = ivec4(leave, -1, -1, floatBitsToInt(t));
}
