import { defineConfig } from "vitest/config";

declare const process: { env: Record<string, string | undefined> };
const api = process.env.DRIFTNAV_API ?? "http://127.0.0.1:8000";

// The API runs on 127.0.0.1:8000 (`driftnav serve`; DRIFTNAV_API=http://host:port for another);
// the dev and preview servers forward /api to it so the app is served from one origin in
// development as in production (frontend/dist served at / by the API).
export default defineConfig({
  base: "./",
  server: {
    host: "127.0.0.1",
    proxy: { "/api": { target: api, changeOrigin: false } },
  },
  preview: { host: "127.0.0.1", proxy: { "/api": { target: api, changeOrigin: false } } },
  build: { outDir: "dist", emptyOutDir: true, sourcemap: true, chunkSizeWarningLimit: 800 },
  test: { include: ["src/**/*.test.ts"], environment: "node" },
});
