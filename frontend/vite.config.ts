import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { dirname, join } from "node:path";
import { defineConfig, type Plugin } from "vite";

// Swagger UI's script, style and icon in dist/swagger/, for the server's /docs: on a clinic's
// network without internet access, FastAPI's default (a CDN) leaves that page blank.
const SWAGGER_FILES = ["swagger-ui-bundle.js", "swagger-ui.css", "favicon-32x32.png"];

function swaggerUi(): Plugin {
  return {
    name: "tremorlab-swagger-ui",
    apply: "build",
    generateBundle() {
      const require = createRequire(import.meta.url);
      const dir = dirname(require.resolve("swagger-ui-dist/package.json"));
      for (const name of SWAGGER_FILES) {
        this.emitFile({ type: "asset", fileName: `swagger/${name}`, source: readFileSync(join(dir, name)) });
      }
    },
  };
}

// The dashboard is served by FastAPI at `/` from frontend/dist; in `npm run dev`, API calls are
// proxied to a backend started with `tremorlab serve` (default 127.0.0.1:8000).
export default defineConfig({
  plugins: [swaggerUi()],
  esbuild: { jsx: "automatic", jsxImportSource: "preact" },
  oxc: { jsx: { runtime: "automatic", importSource: "preact" } },
  build: { outDir: "dist", emptyOutDir: true, sourcemap: true, chunkSizeWarningLimit: 800 },
  server: {
    proxy: {
      "/api": { target: "http://127.0.0.1:8000", ws: true },
      "/health": "http://127.0.0.1:8000",
    },
  },
  test: { environment: "node", include: ["src/**/*.test.ts", "src/**/*.test.tsx"] },
} as never);
