/** Placing a raster by its corners: pure geometry (no Leaflet, so it is unit-tested). */

export type Pt = { x: number; y: number };

/** The CSS `matrix(a, b, c, d, e, f)` mapping image pixels (0,0)→nw, (w,0)→ne, (0,h)→sw. */
export function cornerMatrix(nw: Pt, ne: Pt, sw: Pt, w: number, h: number): [number, number, number, number, number, number] {
  return [(ne.x - nw.x) / w, (ne.y - nw.y) / w, (sw.x - nw.x) / h, (sw.y - nw.y) / h, nw.x, nw.y];
}

/** lon/lat of a point inside the image (fractions fx across, fy down from the top), by
 * bilinear interpolation of the corners [SW, SE, NE, NW] ([lon, lat] each). */
export function imagePointLonLat(corners: readonly (readonly [number, number])[], fx: number, fy: number): [number, number] {
  const [sw, se, ne, nw] = corners as [readonly [number, number], readonly [number, number], readonly [number, number], readonly [number, number]];
  const top = [nw[0] + (ne[0] - nw[0]) * fx, nw[1] + (ne[1] - nw[1]) * fx];
  const bottom = [sw[0] + (se[0] - sw[0]) * fx, sw[1] + (se[1] - sw[1]) * fx];
  return [top[0]! + (bottom[0]! - top[0]!) * fy, top[1]! + (bottom[1]! - top[1]!) * fy];
}

