// The report's mesh viewer: it reads a binary glTF (.glb, the format `--export` writes:
// float positions, optional COLOR_0 as normalised bytes, 32-bit indices) and draws it with
// WebGL 2: an orbit camera around the mesh's centre with the scene's "up" kept vertical,
// flat shading from screen-space derivatives, vertex colours or grey, optional back-face
// culling (a room's walls face inwards, so culling lets the orbit look into it). It draws
// on demand, after each interaction.
(function () {
  'use strict';
  var status = document.getElementById('viewer-status');
  var canvas = document.getElementById('viewer');
  function report(text, nonblank) {
    status.textContent = text;
    status.setAttribute('data-nonblank', String(nonblank));
  }
  var data;
  try {
    data = JSON.parse(document.getElementById('mesh-data').textContent);
  } catch (e) {
    report('The mesh data could not be read: ' + e, 0);
    return;
  }
  if (!data.faces) {
    report('No mesh in this run yet.', 0);
    return;
  }
  var gl = canvas.getContext('webgl2', { antialias: true, preserveDrawingBuffer: true });
  if (!gl) {
    report('WebGL 2 is not available in this browser; the mesh itself is surface/mesh.ply.', 0);
    return;
  }
  function bytes(s) {
    var b = atob(s), u = new Uint8Array(b.length);
    for (var i = 0; i < b.length; i++) u[i] = b.charCodeAt(i);
    return u;
  }
  // The one mesh of a .glb: each attribute's bytes and the position accessor's bounds.
  function readGlb(u8) {
    var dv = new DataView(u8.buffer, u8.byteOffset, u8.byteLength);
    if (u8.length < 28 || dv.getUint32(0, true) !== 0x46546C67 || dv.getUint32(4, true) !== 2) {
      throw new Error('not a binary glTF 2.0 file');
    }
    var jsonLength = dv.getUint32(12, true);
    if (dv.getUint32(16, true) !== 0x4E4F534A) throw new Error('the first chunk is not JSON');
    var doc = JSON.parse(new TextDecoder().decode(u8.subarray(20, 20 + jsonLength)));
    var binAt = 20 + jsonLength;
    if (dv.getUint32(binAt + 4, true) !== 0x004E4942) throw new Error('the second chunk is not the buffer');
    var bin = u8.subarray(binAt + 8, binAt + 8 + dv.getUint32(binAt, true));
    var prim = doc.meshes[0].primitives[0];
    function accessor(i) {
      var a = doc.accessors[i], v = doc.bufferViews[a.bufferView], at = (v.byteOffset || 0) + (a.byteOffset || 0);
      return { info: a, bytes: bin.slice(at, (v.byteOffset || 0) + v.byteLength) };
    }
    var pos = accessor(prim.attributes.POSITION);
    return {
      positions: pos.bytes,
      min: pos.info.min,
      max: pos.info.max,
      colors: prim.attributes.COLOR_0 === undefined ? null : accessor(prim.attributes.COLOR_0),
      indices: accessor(prim.indices)
    };
  }
  var glb;
  try {
    var file = bytes(data.glb);
    glb = readGlb(file);
    var link = document.getElementById('download');
    link.href = URL.createObjectURL(new Blob([file], { type: 'model/gltf-binary' }));
    link.hidden = false;
  } catch (e) {
    report('The mesh could not be read: ' + e.message, 0);
    return;
  }

  var VS = '#version 300 es\n' +
    'layout(location=0) in vec3 q; layout(location=1) in vec4 c;\n' +
    'uniform mat4 mv, proj; out vec3 vp; out vec3 vc;\n' +
    'void main() { vec4 p = mv * vec4(q, 1.0); vp = p.xyz; vc = c.rgb; gl_Position = proj * p; }\n';
  var FS = '#version 300 es\nprecision highp float;\n' +
    'in vec3 vp; in vec3 vc; uniform int useColor; out vec4 o;\n' +
    'void main() { vec3 n = normalize(cross(dFdx(vp), dFdy(vp))); float l = abs(dot(n, normalize(-vp)));\n' +
    '  vec3 base = useColor == 1 ? vc : vec3(0.8); o = vec4(base * (0.3 + 0.7 * l), 1.0); }\n';
  function shader(type, src) {
    var s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  var prog = gl.createProgram();
  try {
    gl.attachShader(prog, shader(gl.VERTEX_SHADER, VS));
    gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
  } catch (e) {
    report('The viewer\'s shaders did not compile: ' + e.message, 0);
    return;
  }
  var vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  function attribute(loc, array, size, type, normalized) {
    var b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, array, gl.STATIC_DRAW);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, size, type, normalized, 0, 0);
  }
  attribute(0, glb.positions, 3, gl.FLOAT, false);
  if (glb.colors) {
    var ci = glb.colors.info;
    attribute(1, glb.colors.bytes, ci.type === 'VEC4' ? 4 : 3, ci.componentType, !!ci.normalized);
  } else {
    gl.vertexAttrib4f(1, 0.75, 0.75, 0.75, 1);
  }
  var ib = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, glb.indices.bytes, gl.STATIC_DRAW);
  var count = glb.indices.info.count;
  var u = {};
  ['mv', 'proj', 'useColor'].forEach(function (n) { u[n] = gl.getUniformLocation(prog, n); });

  // Vector helpers on plain arrays.
  function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function mul(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function unit(a) { var l = Math.sqrt(dot(a, a)) || 1; return mul(a, 1 / l); }

  var up = unit(data.up);
  // Two horizontal directions completing `up` to a basis.
  var e1 = unit(cross(up, Math.abs(up[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0]));
  var e2 = cross(up, e1);
  var extent = sub(glb.max, glb.min);
  var centre = add(glb.min, mul(extent, 0.5));
  var radius = Math.max(0.5 * Math.sqrt(dot(extent, extent)), 1e-9);
  var FOV = 45 * Math.PI / 180;
  var view;
  function reset() {
    view = { yaw: 0.8, pitch: 0.6, dist: radius / Math.sin(FOV / 2) * 1.05, target: centre.slice() };
  }
  reset();

  function eye() {
    var h = add(mul(e1, Math.cos(view.yaw)), mul(e2, Math.sin(view.yaw)));
    return add(view.target, mul(add(mul(h, Math.cos(view.pitch)), mul(up, Math.sin(view.pitch))), view.dist));
  }
  function lookAt(from) {
    var f = unit(sub(view.target, from));
    var r = unit(cross(f, up));
    var v = cross(r, f);
    return new Float32Array([
      r[0], v[0], -f[0], 0, r[1], v[1], -f[1], 0, r[2], v[2], -f[2], 0,
      -dot(r, from), -dot(v, from), dot(f, from), 1]);
  }
  function perspective(aspect, near, far) {
    var t = 1 / Math.tan(FOV / 2);
    return new Float32Array([t / aspect, 0, 0, 0, 0, t, 0, 0, 0, 0, (far + near) / (near - far), -1,
      0, 0, 2 * far * near / (near - far), 0]);
  }
  var colors = document.getElementById('colors');
  var cull = document.getElementById('cull');
  if (!glb.colors) colors.checked = false;
  var BG = [0.125, 0.141, 0.165];

  function draw() {
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(BG[0], BG[1], BG[2], 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    if (cull.checked) gl.enable(gl.CULL_FACE); else gl.disable(gl.CULL_FACE);
    gl.cullFace(gl.BACK);
    gl.frontFace(gl.CCW);
    gl.useProgram(prog);
    gl.bindVertexArray(vao);
    var from = eye();
    gl.uniformMatrix4fv(u.mv, false, lookAt(from));
    gl.uniformMatrix4fv(u.proj, false, perspective(canvas.width / canvas.height, view.dist * 0.01, view.dist + 4 * radius));
    gl.uniform1i(u.useColor, colors.checked ? 1 : 0);
    gl.drawElements(gl.TRIANGLES, count, gl.UNSIGNED_INT, 0);
  }
  var pending = false;
  function redraw() {
    if (pending) return;
    pending = true;
    requestAnimationFrame(function () { pending = false; draw(); });
  }

  // How much of the canvas the mesh covers, read back right after the first draw.
  draw();
  var px = new Uint8Array(canvas.width * canvas.height * 4);
  gl.readPixels(0, 0, canvas.width, canvas.height, gl.RGBA, gl.UNSIGNED_BYTE, px);
  var covered = 0;
  for (var i = 0; i < px.length; i += 4) {
    if (Math.abs(px[i] - BG[0] * 255) + Math.abs(px[i + 1] - BG[1] * 255) + Math.abs(px[i + 2] - BG[2] * 255) > 12) covered++;
  }
  report(count / 3 + ' faces, ' + data.vertices + ' vertices; the mesh covers ' +
    (100 * covered / (canvas.width * canvas.height)).toFixed(1) + ' % of the view.', covered);

  var drag = null;
  canvas.addEventListener('pointerdown', function (e) {
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener('pointermove', function (e) {
    if (!drag) return;
    var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX;
    drag.y = e.clientY;
    if (drag.pan) {
      var f = unit(sub(view.target, eye()));
      var r = unit(cross(f, up));
      var v = cross(r, f);
      var k = view.dist * 2 * Math.tan(FOV / 2) / canvas.clientHeight;
      view.target = add(view.target, add(mul(r, -dx * k), mul(v, dy * k)));
    } else {
      view.yaw -= dx * 0.01;
      view.pitch = Math.max(-1.55, Math.min(1.55, view.pitch + dy * 0.01));
    }
    redraw();
  });
  canvas.addEventListener('pointerup', function () { drag = null; });
  canvas.addEventListener('contextmenu', function (e) { e.preventDefault(); });
  canvas.addEventListener('wheel', function (e) {
    e.preventDefault();
    view.dist *= Math.exp(e.deltaY * 0.001);
    redraw();
  }, { passive: false });
  canvas.addEventListener('dblclick', function () { reset(); redraw(); });
  document.getElementById('reset').addEventListener('click', function () { reset(); redraw(); });
  colors.addEventListener('change', redraw);
  cull.addEventListener('change', redraw);
})();
