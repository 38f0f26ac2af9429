// The HUD on the pilot's left controller: a canvas drawn only when its text changes, shown on a
// small panel tilted towards the pilot's eyes.
import * as THREE from "three";

const WIDTH_PX = 512;
const ROW_PX = 40;

export class Hud {
  constructor() {
    this.canvas = document.createElement("canvas");
    this.canvas.width = WIDTH_PX;
    this.canvas.height = ROW_PX * 11 + 16;
    this.texture = new THREE.CanvasTexture(this.canvas);
    const aspect = this.canvas.height / this.canvas.width;
    this.mesh = new THREE.Mesh(
      new THREE.PlaneGeometry(0.16, 0.16 * aspect),
      new THREE.MeshBasicMaterial({ map: this.texture, transparent: true, depthTest: false }),
    );
    this.mesh.renderOrder = 5;
    this.mesh.position.set(0, 0.06, -0.04); // above the left controller, facing up and back
    this.mesh.rotation.x = -Math.PI / 4;
    this.drawn = "";
  }

  draw(lines, banner) {
    const text = JSON.stringify([lines, banner]);
    if (text === this.drawn) return;
    this.drawn = text;
    const context = this.canvas.getContext("2d");
    context.clearRect(0, 0, this.canvas.width, this.canvas.height);
    context.fillStyle = banner ? "rgba(150, 0, 0, 0.85)" : "rgba(10, 14, 20, 0.8)";
    context.fillRect(0, 0, this.canvas.width, this.canvas.height);
    context.font = "26px sans-serif";
    context.textBaseline = "top";
    lines.forEach(([label, value], row) => {
      context.fillStyle = "#9fb3c8";
      context.fillText(label, 16, 12 + row * ROW_PX);
      context.fillStyle = "#ffffff";
      context.fillText(String(value).slice(0, 30), 150, 12 + row * ROW_PX);
    });
    this.texture.needsUpdate = true;
  }
}
