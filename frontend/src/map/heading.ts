/** Heading arrows read back from the heading preview PNG: the server draws the bearing as hue
 * (red north, clockwise, full saturation and value), so a pixel's hue is its bearing to within
 * about 1.4° (8-bit channels). */

/** Hue in degrees [0, 360) of an RGB colour, or null for grey/black (no heading). */
export function hueOf(r: number, g: number, b: number): number | null {
  const max = Math.max(r, g, b), min = Math.min(r, g, b);
  const d = max - min;
  if (d === 0) return null;
  let hue: number;
  if (max === r) hue = ((g - b) / d) % 6;
  else if (max === g) hue = (b - r) / d + 2;
  else hue = (r - g) / d + 4;
  return ((hue * 60) % 360 + 360) % 360;
}

export interface HeadingSample {
  col: number;
  row: number;
  bearing: number;
}

/** Bearings at every `stride`-th pixel (centred in its block) of RGBA pixels `data`
 * (width × height, row 0 north), skipping transparent pixels. */
export function sampleHeadings(data: Uint8ClampedArray | Uint8Array, width: number, height: number, stride: number): HeadingSample[] {
  const out: HeadingSample[] = [];
  const s = Math.max(1, Math.floor(stride));
  const off = Math.floor(s / 2);
  for (let row = off; row < height; row += s) {
    for (let col = off; col < width; col += s) {
      const i = (row * width + col) * 4;
      if (data[i + 3]! < 128) continue;
      const hue = hueOf(data[i]!, data[i + 1]!, data[i + 2]!);
      if (hue !== null) out.push({ col, row, bearing: hue });
    }
  }
  return out;
}

/** Stride (pixels) so that about `target` arrows cover a width × height raster. */
export function strideFor(width: number, height: number, target: number): number {
  if (target <= 0) return Math.max(width, height);
  return Math.max(1, Math.round(Math.sqrt((width * height) / target)));
}
