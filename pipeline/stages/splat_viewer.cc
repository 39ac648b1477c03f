#include "pipeline/stages/splat_viewer.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <sstream>

#include "io/atomic_file.h"

namespace sparsenvs {
namespace {

std::string Base64(const std::string& bytes) {
  static const char* table = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  for (size_t i = 0; i < bytes.size(); i += 3) {
    const uint32_t a = static_cast<uint8_t>(bytes[i]), b = i + 1 < bytes.size() ? static_cast<uint8_t>(bytes[i + 1]) : 0,
                   c = i + 2 < bytes.size() ? static_cast<uint8_t>(bytes[i + 2]) : 0;
    const uint32_t v = a << 16 | b << 8 | c;
    out += table[v >> 18 & 63], out += table[v >> 12 & 63];
    out += i + 1 < bytes.size() ? table[v >> 6 & 63] : '=';
    out += i + 2 < bytes.size() ? table[v & 63] : '=';
  }
  return out;
}

// Per Gaussian 16 floats (four RGBA texels): centre and opacity; covariance xx xy xz yy; yz zz and
// the colour's constant part C0 sh0 + 0.5 in red; green and blue, then for red, green and blue the
// three degree-1 terms C1 sh1..3 as bytes q1 + 256 q2 + 65536 q3 (q = 127 + round(127 v / scale),
// `scale` the largest |C1 sh| of the page, so that a zero stays zero and 16 M is exact in a float).
std::string Pack(const Splats& s, const std::vector<size_t>& which, float* scale) {
  const auto coefficient = [&](size_t i, int ch, int k) { return s.sh[3 * kSplatShCoefficients * i + kSplatShCoefficients * ch + k]; };
  *scale = 0;
  for (size_t i : which)
    for (int ch = 0; ch < 3; ++ch)
      for (int k = 1; k < kSplatShCoefficients; ++k) *scale = std::max(*scale, std::abs(kShC1 * coefficient(i, ch, k)));
  std::vector<float> data(16 * which.size());
  for (size_t n = 0; n < which.size(); ++n) {
    const size_t i = which[n];
    float* d = &data[16 * n];
    for (int c = 0; c < 3; ++c) d[c] = s.position[3 * i + c];
    d[3] = 1 / (1 + std::exp(-s.opacity[i]));
    const std::array<double, 9> cov = SplatCovariance(s, i);
    d[4] = cov[0], d[5] = cov[1], d[6] = cov[2], d[7] = cov[4], d[8] = cov[5], d[9] = cov[8];
    for (int ch = 0; ch < 3; ++ch) {
      d[10 + ch] = kShC0 * coefficient(i, ch, 0) + 0.5f;
      int packed = 0;
      for (int k = 1; k < kSplatShCoefficients; ++k) {
        const float v = *scale > 0 ? kShC1 * coefficient(i, ch, k) / *scale : 0.0f;
        packed += static_cast<int>(127 + std::lround(127 * std::clamp(v, -1.0f, 1.0f))) << (8 * (k - 1));
      }
      d[13 + ch] = static_cast<float>(packed);
    }
  }
  return std::string(reinterpret_cast<const char*>(data.data()), data.size() * sizeof(float));
}

// The page's script: WebGL2, no libraries. The camera follows io/camera.h (x_cam = R (x - C), OpenCV
// axes, pixel centres at +0.5); each Gaussian's footprint and colour are the rasteriser's
// (model/splats.h: degree-1 spherical harmonics of the direction from the camera, clamped at 0).
constexpr char kScript[] = R"JS(
const canvas = document.getElementById('view');
const gl = canvas.getContext('webgl2', {antialias: false, preserveDrawingBuffer: true, premultipliedAlpha: false});
const info = document.getElementById('info');
if (!gl) { info.textContent = 'This browser has no WebGL2.'; throw new Error('no webgl2'); }
const raw = atob(DATA.splats);
const bytes = new Uint8Array(raw.length);
for (let i = 0; i < raw.length; ++i) bytes[i] = raw.charCodeAt(i);
const S = new Float32Array(bytes.buffer);
const STRIDE = 16, N = S.length / STRIDE, PER_ROW = 512;
const vs = `#version 300 es
precision highp float; precision highp int;
uniform highp sampler2D u_data;
uniform mat3 u_Rt;  // R transposed (the row-major R read as columns)
uniform vec3 u_C;
uniform vec4 u_K;   // fx fy cx cy, in canvas pixels
uniform vec2 u_size;
uniform float u_sh_scale;
in uint a_index;
out vec4 v_colour; out vec3 v_conic; out vec2 v_offset;
void main() {
  int i = int(a_index);
  ivec2 base = ivec2((i % ${PER_ROW}) * 4, i / ${PER_ROW});
  vec4 t0 = texelFetch(u_data, base, 0), t1 = texelFetch(u_data, base + ivec2(1, 0), 0), t2 = texelFetch(u_data, base + ivec2(2, 0), 0);
  vec4 t3 = texelFetch(u_data, base + ivec2(3, 0), 0);
  vec3 t = transpose(u_Rt) * (t0.xyz - u_C);
  gl_Position = vec4(0.0, 0.0, 2.0, 1.0);
  if (t.z < 0.01) return;
  float fx = u_K.x, fy = u_K.y;
  float jx = clamp(t.x / t.z, -1.3 * u_K.z / fx, 1.3 * (u_size.x - u_K.z) / fx) * t.z;
  float jy = clamp(t.y / t.z, -1.3 * u_K.w / fy, 1.3 * (u_size.y - u_K.w) / fy) * t.z;
  vec3 a0 = u_Rt * vec3(fx / t.z, 0.0, -fx * jx / (t.z * t.z));
  vec3 a1 = u_Rt * vec3(0.0, fy / t.z, -fy * jy / (t.z * t.z));
  mat3 cov = mat3(t1.x, t1.y, t1.z, t1.y, t1.w, t2.x, t1.z, t2.x, t2.y);
  float A = dot(a0, cov * a0) + 0.3, B = dot(a0, cov * a1), C = dot(a1, cov * a1) + 0.3;
  float det = A * C - B * B;
  float k2 = 2.0 * log(255.0 * t0.w);
  if (!(det > 0.0) || !(k2 > 0.0)) return;
  vec2 corner = vec2(float(gl_VertexID & 1), float(gl_VertexID >> 1)) * 2.0 - 1.0;
  v_offset = corner * sqrt(k2) * vec2(sqrt(A), sqrt(C));
  vec2 pixel = vec2(fx * t.x / t.z + u_K.z, fy * t.y / t.z + u_K.w) + v_offset;
  gl_Position = vec4(2.0 * pixel.x / u_size.x - 1.0, 1.0 - 2.0 * pixel.y / u_size.y, 0.0, 1.0);
  v_conic = vec3(C, -B, A) / det;
  vec3 dir = normalize(t0.xyz - u_C), rgb = vec3(t2.z, t2.w, t3.x);
  for (int ch = 0; ch < 3; ++ch) {
    float p = t3[ch + 1];
    vec3 s1 = (vec3(mod(p, 256.0), mod(floor(p / 256.0), 256.0), floor(p / 65536.0)) - 127.0) / 127.0 * u_sh_scale;
    rgb[ch] += -dir.y * s1.x + dir.z * s1.y - dir.x * s1.z;
  }
  v_colour = vec4(clamp(rgb, 0.0, 1.0), t0.w);
}`;
const fs = `#version 300 es
precision highp float;
in vec4 v_colour; in vec3 v_conic; in vec2 v_offset;
out vec4 o;
void main() {
  vec2 d = v_offset;
  float power = -0.5 * (v_conic.x * d.x * d.x + v_conic.z * d.y * d.y) - v_conic.y * d.x * d.y;
  if (power > 0.0) discard;
  float a = min(0.99, v_colour.a * exp(power));
  if (a < 1.0 / 255.0) discard;
  o = vec4(v_colour.rgb * a, a);
}`;
function shader(type, source) {
  const s = gl.createShader(type);
  gl.shaderSource(s, source);
  gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
  return s;
}
const program = gl.createProgram();
gl.attachShader(program, shader(gl.VERTEX_SHADER, vs));
gl.attachShader(program, shader(gl.FRAGMENT_SHADER, fs));
gl.linkProgram(program);
if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(program));
gl.useProgram(program);
const rows = Math.ceil(N / PER_ROW);
const texels = new Float32Array(PER_ROW * 4 * rows * 4);
texels.set(S);
const texture = gl.createTexture();
gl.bindTexture(gl.TEXTURE_2D, texture);
gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, PER_ROW * 4, rows, 0, gl.RGBA, gl.FLOAT, texels);
gl.uniform1i(gl.getUniformLocation(program, 'u_data'), 0);
gl.uniform1f(gl.getUniformLocation(program, 'u_sh_scale'), DATA.sh_scale);
const order = new Uint32Array(N);
const indexBuffer = gl.createBuffer();
const vao = gl.createVertexArray();
gl.bindVertexArray(vao);
gl.bindBuffer(gl.ARRAY_BUFFER, indexBuffer);
gl.bufferData(gl.ARRAY_BUFFER, order, gl.DYNAMIC_DRAW);
const loc = gl.getAttribLocation(program, 'a_index');
gl.enableVertexAttribArray(loc);
gl.vertexAttribIPointer(loc, 1, gl.UNSIGNED_INT, 0, 0);
gl.vertexAttribDivisor(loc, 1);
gl.disable(gl.DEPTH_TEST);
gl.enable(gl.BLEND);
gl.blendFunc(gl.ONE, gl.ONE_MINUS_SRC_ALPHA);

// The camera: R row-major (world to camera), centre C; it orbits `target`.
let R = DATA.rotation.slice(), C = DATA.centre.slice(), target = DATA.target.slice();
const row = (m, r) => [m[3 * r], m[3 * r + 1], m[3 * r + 2]];
function rotate(axis, angle) {  // the camera turned by `angle` about a world axis through target
  const [x, y, z] = axis, c = Math.cos(angle), s = Math.sin(angle), t = 1 - c;
  const Q = [t * x * x + c, t * x * y - s * z, t * x * z + s * y, t * x * y + s * z, t * y * y + c, t * y * z - s * x,
             t * x * z - s * y, t * y * z + s * x, t * z * z + c];
  const d = [C[0] - target[0], C[1] - target[1], C[2] - target[2]];
  for (let r = 0; r < 3; ++r) C[r] = target[r] + Q[3 * r] * d[0] + Q[3 * r + 1] * d[1] + Q[3 * r + 2] * d[2];
  const next = new Array(9);  // R Q^T
  for (let r = 0; r < 3; ++r)
    for (let k = 0; k < 3; ++k) next[3 * r + k] = R[3 * r] * Q[3 * k] + R[3 * r + 1] * Q[3 * k + 1] + R[3 * r + 2] * Q[3 * k + 2];
  R = next;
}
function orbit(dx, dy) {
  const up = row(R, 1).map(v => -v), right = row(R, 0);
  rotate(up, -dx);
  rotate(right, dy);
}
function resize() {
  const scale = Math.min(window.innerWidth / DATA.width, (window.innerHeight - 40) / DATA.height, 2);
  canvas.width = Math.max(16, Math.round(DATA.width * scale));
  canvas.height = Math.max(16, Math.round(DATA.height * scale));
}
const buckets = new Uint32Array(65536 + 1);
const keys = new Uint16Array(N);
function draw() {
  // Back to front: a counting sort on 16-bit depth keys.
  const z = row(R, 2);
  let lo = Infinity, hi = -Infinity;
  const depth = new Float32Array(N);
  for (let i = 0; i < N; ++i) {
    const d = z[0] * (S[STRIDE * i] - C[0]) + z[1] * (S[STRIDE * i + 1] - C[1]) + z[2] * (S[STRIDE * i + 2] - C[2]);
    depth[i] = d;
    if (d > 0) lo = Math.min(lo, d), hi = Math.max(hi, d);
  }
  if (!(hi > lo)) lo = 0, hi = 1;
  buckets.fill(0);
  for (let i = 0; i < N; ++i) {
    const k = 65535 - Math.max(0, Math.min(65535, Math.floor((depth[i] - lo) / (hi - lo) * 65535)));
    keys[i] = k;
    ++buckets[k + 1];
  }
  for (let k = 0; k < 65536; ++k) buckets[k + 1] += buckets[k];
  for (let i = 0; i < N; ++i) order[buckets[keys[i]]++] = i;
  gl.bindBuffer(gl.ARRAY_BUFFER, indexBuffer);
  gl.bufferSubData(gl.ARRAY_BUFFER, 0, order);
  const s = canvas.width / DATA.width;
  gl.viewport(0, 0, canvas.width, canvas.height);
  gl.clearColor(DATA.background[0], DATA.background[1], DATA.background[2], 1);
  gl.clear(gl.COLOR_BUFFER_BIT);
  gl.uniformMatrix3fv(gl.getUniformLocation(program, 'u_Rt'), false, R);
  gl.uniform3fv(gl.getUniformLocation(program, 'u_C'), C);
  gl.uniform4f(gl.getUniformLocation(program, 'u_K'), DATA.fx * s, DATA.fy * s, DATA.cx * s, DATA.cy * s);
  gl.uniform2f(gl.getUniformLocation(program, 'u_size'), canvas.width, canvas.height);
  gl.drawArraysInstanced(gl.TRIANGLE_STRIP, 0, 4, N);
  info.textContent = `${N} splats. Drag: orbit; right-drag: pan; wheel: zoom.`;
  document.title = DATA.title + ' (drawn)';
}
let pending = false;
function redraw() { if (!pending) { pending = true; requestAnimationFrame(() => { pending = false; draw(); }); } }
let drag = null;
canvas.addEventListener('contextmenu', e => e.preventDefault());
canvas.addEventListener('mousedown', e => { drag = {x: e.clientX, y: e.clientY, pan: e.button === 2}; });
window.addEventListener('mouseup', () => { drag = null; });
window.addEventListener('mousemove', e => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
  drag.x = e.clientX, drag.y = e.clientY;
  if (drag.pan) {
    const d = Math.hypot(C[0] - target[0], C[1] - target[1], C[2] - target[2]), f = DATA.fx * canvas.width / DATA.width;
    const right = row(R, 0), down = row(R, 1);
    for (let k = 0; k < 3; ++k) {
      const m = (-dx * right[k] - dy * down[k]) * d / f;
      C[k] += m, target[k] += m;
    }
  } else {
    orbit(dx * 0.005, dy * 0.005);
  }
  redraw();
});
canvas.addEventListener('wheel', e => {
  e.preventDefault();
  const f = Math.exp(e.deltaY * 0.001);
  for (let k = 0; k < 3; ++k) C[k] = target[k] + (C[k] - target[k]) * f;
  redraw();
}, {passive: false});
window.addEventListener('resize', () => { resize(); redraw(); });
// #yaw=A&pitch=B (radians): open turned from the source camera (used by the page's test).
const hash = new URLSearchParams(location.hash.slice(1));
orbit(parseFloat(hash.get('yaw') || '0'), parseFloat(hash.get('pitch') || '0'));
resize();
draw();
)JS";

}  // namespace

void WriteSplatViewer(const std::filesystem::path& path, const Splats& splats, const Camera& camera, const Rigid3& cam_from_world,
                      const Eigen::Vector3d& target, const std::string& title) {
  splats.CheckShapes();
  std::vector<size_t> which(splats.size());
  std::iota(which.begin(), which.end(), 0);
  if (which.size() > kViewerMaxSplats) {
    std::nth_element(which.begin(), which.begin() + kViewerMaxSplats, which.end(),
                     [&](size_t a, size_t b) { return splats.opacity[a] > splats.opacity[b]; });
    which.resize(kViewerMaxSplats);
    std::sort(which.begin(), which.end());
  }
  float sh_scale = 0;
  const std::string packed = Base64(Pack(splats, which, &sh_scale));
  std::ostringstream data;
  data.precision(17);
  std::string plain = title;
  for (char& c : plain)
    if (c == '<' || c == '>' || c == '&' || c == '"' || c == '\\') c = '_';
  data << "{\"title\": \"" << plain << "\", \"width\": " << camera.width << ", \"height\": " << camera.height << ", \"fx\": " << camera.fx
       << ", \"fy\": " << camera.fy << ", \"cx\": " << camera.cx << ", \"cy\": " << camera.cy << ", \"rotation\": [";
  for (int i = 0; i < 9; ++i) data << (i ? ", " : "") << cam_from_world.rotation(i / 3, i % 3);
  data << "], \"centre\": [" << cam_from_world.centre.x() << ", " << cam_from_world.centre.y() << ", " << cam_from_world.centre.z()
       << "], \"target\": [" << target.x() << ", " << target.y() << ", " << target.z() << "], \"background\": [0, 0, 0], \"sh_scale\": " << sh_scale
       << ", \"splats\": \"" << packed << "\"}";
  std::ostringstream page;
  page << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" << plain << "</title>\n"
       << "<style>body{margin:0;background:#111;color:#ccc;font:14px sans-serif}canvas{display:block;margin:0 auto;cursor:grab}"
          "#info{padding:8px 12px;height:24px;white-space:nowrap;overflow:hidden}</style></head>\n<body><div id=\"info\">loading…</div><canvas id=\"view\"></canvas>\n"
       << "<script>\nconst DATA = " << data.str() << ";\n" << kScript << "</script></body></html>\n";
  WriteFileAtomic(path, page.str());
}

}  // namespace sparsenvs
