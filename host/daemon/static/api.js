// The station's API: every call carries the key the user signed in with.
const KEY_ITEM = "adahost.apiKey";

export class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

export const auth = {
  key: localStorage.getItem(KEY_ITEM) || "",
  save(key) { this.key = key; localStorage.setItem(KEY_ITEM, key); },
  forget() { this.key = ""; localStorage.removeItem(KEY_ITEM); },
};

export async function api(path, { method = "GET", json, body, query, raw = false } = {}) {
  const headers = {};
  if (auth.key) headers["X-Api-Key"] = auth.key;
  if (json !== undefined) { headers["Content-Type"] = "application/json"; body = JSON.stringify(json); }
  let url = path;
  if (query) {
    const q = new URLSearchParams();
    for (const [k, v] of Object.entries(query)) {
      for (const item of [].concat(v)) if (item !== undefined && item !== null) q.append(k, item);
    }
    url += (url.includes("?") ? "&" : "?") + q;
  }
  let response;
  try {
    response = await fetch(url, { method, headers, body });
  } catch (err) {
    throw new ApiError(0, "cannot reach the station (is the daemon running?)");
  }
  if (!response.ok) {
    let message = `${response.status} ${response.statusText}`;
    try { message = (await response.json()).error || message; } catch (_) { /* not JSON */ }
    throw new ApiError(response.status, message);
  }
  if (raw) return response;
  if (response.status === 204) return null;
  return response.json();
}

export function eventsUrl() {
  return "/api/v1/events" + (auth.key ? "?apikey=" + encodeURIComponent(auth.key) : "");
}
