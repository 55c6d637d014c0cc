// 3-D view of the robot (its URDF's collision meshes, placed by the link poses the server computes from the
// joint state), the objects' keypoints, the model's constraints (blue polylines) and the TCPs; three.js vendored in vendor/three-bundle.min.js (MIT).
import * as THREE from "three-bundle";

const COLOURS = { robot: 0xb8c0cc, hand: 0xd9a07a, keypoint: 0x3fbf6a, tcp: 0xe04040, constraint: 0x4d7cff };

export async function createView(box, auth) {
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  box.replaceChildren(renderer.domElement);
  const scene = new THREE.Scene(); scene.background = new THREE.Color(0x20242c);
  THREE.Object3D.DEFAULT_UP.set(0, 0, 1);
  const camera = new THREE.PerspectiveCamera(45, 1, 0.05, 50);
  camera.up.set(0, 0, 1); camera.position.set(2.0, -1.2, 1.7);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  controls.target.set(0.4, 0, 0.95); controls.update();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5); sun.position.set(2, -2, 4); scene.add(sun);
  const grid = new THREE.GridHelper(4, 20, 0x555555, 0x383838); grid.rotation.x = Math.PI / 2; scene.add(grid);
  scene.add(new THREE.AxesHelper(0.3));

  const resize = () => { const w = box.clientWidth, h = box.clientHeight; renderer.setSize(w, h, false); camera.aspect = w / h; camera.updateProjectionMatrix(); };
  new ResizeObserver(resize).observe(box); resize();

  // robot: one group per link, its meshes at their URDF origins
  const r = await fetch("/v1/console/robot", { headers: auth() });
  if (!r.ok) throw new Error((await r.json()).message);
  const desc = await r.json();
  const links = {};
  const stl = new THREE.STLLoader(), obj = new THREE.OBJLoader();
  const robotMat = new THREE.MeshStandardMaterial({ color: COLOURS.robot, metalness: 0.2, roughness: 0.6 });
  const handMat = new THREE.MeshStandardMaterial({ color: COLOURS.hand, roughness: 0.7 });
  for (const [name, meshes] of Object.entries(desc.links)) {
    const g = new THREE.Group(); g.matrixAutoUpdate = false; links[name] = g; scene.add(g);
    for (const m of meshes) {
      const buf = await (await fetch(m.url, { headers: auth() })).arrayBuffer();
      let node;
      if (m.url.endsWith(".stl")) node = new THREE.Mesh(stl.parse(buf), robotMat);
      else { node = obj.parse(new TextDecoder().decode(buf)); node.traverse((c) => { if (c.isMesh) c.material = handMat; }); }
      node.matrixAutoUpdate = false;
      node.matrix.set(...m.origin).multiply(new THREE.Matrix4().makeScale(...m.scale));
      g.add(node);
    }
  }
  const kpGroup = new THREE.Group(); scene.add(kpGroup);
  const kpMat = new THREE.PointsMaterial({ color: COLOURS.keypoint, size: 0.015 });
  const tcpMat = new THREE.MeshBasicMaterial({ color: COLOURS.tcp });
  const tcps = {};
  const conGroup = new THREE.Group(); scene.add(conGroup);
  const conMat = new THREE.LineBasicMaterial({ color: COLOURS.constraint });

  const reset = (g) => { for (const c of g.children) c.geometry.dispose(); g.clear(); };
  let dirty = true;
  function update(ev) {
    for (const [name, T] of Object.entries(ev.links || {})) if (links[name]) links[name].matrix.set(...T);
    reset(kpGroup);
    for (const pts of Object.values(ev.keypoints || {})) {
      const geo = new THREE.BufferGeometry(); geo.setAttribute("position", new THREE.Float32BufferAttribute(pts.flat(), 3));
      kpGroup.add(new THREE.Points(geo, kpMat));
    }
    reset(conGroup);
    for (const line of ev.constraints || []) {
      const geo = new THREE.BufferGeometry(); geo.setAttribute("position", new THREE.Float32BufferAttribute(line.flat(), 3));
      conGroup.add(new THREE.Line(geo, conMat));
    }
    for (const [side, T] of Object.entries(ev.tcp || {})) {
      if (!tcps[side]) { tcps[side] = new THREE.Mesh(new THREE.SphereGeometry(0.015), tcpMat); scene.add(tcps[side]); }
      if (T.every((v) => v != null)) tcps[side].position.set(T[3], T[7], T[11]);
    }
    dirty = true;
  }
  controls.addEventListener("change", () => { dirty = true; });
  (function loop() { if (dirty) { renderer.render(scene, camera); dirty = false; } requestAnimationFrame(loop); })();
  update({ links: {} });
  return { update };
}
