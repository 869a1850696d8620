// Resumable chunked upload: create, PUT chunks at the server's offset, complete. A dropped
// connection is retried from the offset the server reports, so multi-GB files survive it.
import { api } from "./api.js";

const CHUNK = 8 * 1024 * 1024;
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

export async function uploadFile(file, name, onProgress) {
  const upload = await api("/api/uploads", { method: "POST", body: { filename: file.name, size: file.size, name } });
  let offset = 0, failures = 0;
  while (offset < file.size) {
    const end = Math.min(offset + CHUNK, file.size);
    try {
      const state = await api(`/api/uploads/${upload.id}`, {
        method: "PUT", body: file.slice(offset, end),
        headers: { "Content-Range": `bytes ${offset}-${end - 1}/${file.size}`, "Content-Type": "application/octet-stream" },
      });
      offset = state.offset; failures = 0;
      onProgress(offset / file.size, `${(offset / 1e6).toFixed(1)} of ${(file.size / 1e6).toFixed(1)} MB`);
    } catch (err) {
      if (/^4(0[0-8]|1[0-3]|22)/.test(err.message) && !err.message.startsWith("409")) throw err;
      if (++failures > 8) throw new Error(`upload stopped after repeated failures: ${err.message}`);
      onProgress(offset / file.size, `connection lost, resuming (${failures})…`);
      await sleep(Math.min(1000 * 2 ** failures, 15000));
      offset = (await api(`/api/uploads/${upload.id}`)).offset;
    }
  }
  onProgress(1, "validating the video…");
  return api(`/api/uploads/${upload.id}/complete`, { method: "POST" });
}
