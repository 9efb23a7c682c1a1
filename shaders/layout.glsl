// Generated from src/gpu/layout.rs; do not edit. `tools/build-shaders.sh`
// rewrites it, and a test fails when it differs from the Rust records.

const uint MAX_DEPTH = 8u;
const uint TLAS_STACK = 64u;
const uint GROUP = 8u;
const uint NO_HIT = 4294967295u;
const uint BAD_RAY = 4294967294u;
const uint MODE_RENDER = 0u;
const uint MODE_CLOSEST = 1u;
const uint MODE_OCCLUDED = 2u;
const uint SHADOW_EXACT = 0u;
const uint SHADOW_SHAFT = 1u;
const uint SHADOW_SOLID = 2u;
const uint TLAS_BVH = 0u;
const uint TLAS_LIST = 1u;
const uint LIGHT_POINT = 0u;
const uint LIGHT_DIRECTIONAL = 1u;
const uint SHADOW_NONE = 0u;
const uint SHADOW_BLOCKED = 1u;
const uint SHADOW_LIT = 2u;
const uint MAILBOX = 8u;
const float LOOKUP_ERROR = 3.8146973e-6;
const float T_SLACK = 3.8146973e-6;
const float TINY = 8.271806e-25;
const float PATCH_SHRINK = 0.00012207031;
const float WIDEN = 1.0000005;
const float ROUNDING = 1.9073486e-6;

struct OccWord {
    uint bits;
    uint rank;
}; // 8 bytes

struct Triangle {
    float v[9];
}; // 36 bytes

struct TlasNode {
    float bmin[3];
    uint a;
    float bmax[3];
    uint count;
}; // 32 bytes

struct Placed {
    float to_local[12];
}; // 48 bytes

struct AssetRecord {
    uint64_t children;
    uint64_t occupancy;
    uint64_t shafts;
    uint64_t leaf_offsets;
    uint64_t leaf_tris;
    uint64_t triangles;
    uint64_t solid;
    uint n;
    uint depth;
    uint occupancy_words;
    uint shaft_words;
    float root_min[3];
    float root_size;
}; // 88 bytes

struct InstanceRecord {
    uint asset;
    uint material;
}; // 8 bytes

struct LightRecord {
    uint kind;
    float v[3];
    float color[3];
    float range;
}; // 32 bytes

struct RayRecord {
    float origin[3];
    float tmin;
    float dir[3];
    float tmax;
}; // 32 bytes

struct HitRecord {
    float t;
    uint instance;
    uint prim;
    float u;
    float v;
}; // 20 bytes

struct Params {
    uint64_t assets;
    uint64_t placed;
    uint64_t to_world;
    uint64_t instances;
    uint64_t tlas;
    uint64_t materials;
    uint64_t lights;
    uint64_t rays;
    uint64_t out_;
    uint64_t hits;
    uint64_t shadowed;
    uint tlas_kind;
    uint tlas_nodes;
    uint light_count;
    uint width;
    uint height;
    uint shadow_kind;
    uint shadow_level;
    float shadow_near;
    float ambient;
    float eye[3];
    float forward[3];
    float right[3];
    float up[3];
    float background[3];
    float pixel[2];
    float reach;
    uint pad_;
}; // 200 bytes

struct Push {
    uint64_t params;
    uint mode;
    uint base;
    uint count;
    uint pad_;
}; // 24 bytes
