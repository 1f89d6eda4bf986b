/** An image placed by its four corners (a UTM raster is rotated in lon/lat by the meridian
 * convergence, ~1° at the demo: stretching it over its lon/lat box would misplace its corners
 * by 20–26 m, several cells). The image is drawn with a CSS affine matrix computed from the
 * NW, NE and SW corners in layer pixels. */
import L from "leaflet";

import { cornerMatrix } from "./corners";

export { cornerMatrix, imagePointLonLat } from "./corners";

export interface CornerOverlayOptions extends L.LayerOptions {
  opacity?: number;
  className?: string;
  alt?: string;
}

export class CornerOverlay extends L.Layer {
  private img: HTMLImageElement | null = null;
  private readonly corners: L.LatLng[];
  declare options: CornerOverlayOptions;

  /** `corners`: [SW, SE, NE, NW] as [lon, lat] (the policy preview's `corners`). */
  constructor(private readonly url: string, corners: readonly (readonly [number, number])[], options: CornerOverlayOptions = {}) {
    super(options);
    L.Util.setOptions(this, options);
    this.corners = corners.map(([lon, lat]) => L.latLng(lat, lon));
  }

  override onAdd(map: L.Map): this {
    const img = (this.img = L.DomUtil.create("img", `dn-corner-overlay leaflet-zoom-hide ${this.options.className ?? ""}`) as HTMLImageElement);
    img.alt = this.options.alt ?? "";
    img.style.position = "absolute";
    img.style.left = "0";
    img.style.top = "0";
    img.style.transformOrigin = "0 0";
    img.style.opacity = String(this.options.opacity ?? 1);
    img.style.pointerEvents = "none";
    img.onload = () => this.reset();
    img.src = this.url;
    this.getPane()?.appendChild(img);
    map.on("zoomend viewreset moveend resize", this.reset, this);
    this.reset();
    return this;
  }

  override onRemove(map: L.Map): this {
    map.off("zoomend viewreset moveend resize", this.reset, this);
    this.img?.remove();
    this.img = null;
    return this;
  }

  setOpacity(o: number): void {
    this.options.opacity = o;
    if (this.img) this.img.style.opacity = String(o);
  }

  getElement(): HTMLImageElement | null {
    return this.img;
  }

  private reset(): void {
    const img = this.img;
    const map = (this as unknown as { _map?: L.Map })._map;
    if (!img || !map || !img.naturalWidth) return;
    const [, , ne, nw] = this.corners.map((c) => map.latLngToLayerPoint(c));
    const sw = map.latLngToLayerPoint(this.corners[0]!);
    const m = cornerMatrix(nw!, ne!, sw, img.naturalWidth, img.naturalHeight);
    img.style.width = `${img.naturalWidth}px`;
    img.style.height = `${img.naturalHeight}px`;
    img.style.transform = `matrix(${m.map((v) => v.toFixed(6)).join(",")})`;
  }
}
