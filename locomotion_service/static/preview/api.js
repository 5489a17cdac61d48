// The service's HTTP API as the page uses it. The session token lives in sessionStorage
// (never in a URL) and goes out as the bearer header.
const KEY = "locomotion.session";

export class ApiError extends Error {
  constructor(status, problem) {
    super(problem && problem.detail ? problem.detail : `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

export function savedSession() {
  try {
    const value = JSON.parse(sessionStorage.getItem(KEY) || "null");
    return value && value.id && value.token ? value : null;
  } catch (error) {
    return null;
  }
}

export function saveSession(session) {
  if (session) sessionStorage.setItem(KEY, JSON.stringify({ id: session.id, token: session.token }));
  else sessionStorage.removeItem(KEY);
}

export class Api {
  constructor(session) {
    this.session = session;
  }

  get base() {
    return `/v1/sessions/${encodeURIComponent(this.session.id)}`;
  }

  async request(path, { method = "GET", body, json, as = "json" } = {}) {
    const headers = { Authorization: `Bearer ${this.session.token}` };
    if (json !== undefined) {
      headers["Content-Type"] = "application/json";
      body = JSON.stringify(json);
    }
    const answer = await fetch(path, { method, headers, body });
    if (!answer.ok) {
      let problem = null;
      try { problem = await answer.json(); } catch (error) { problem = null; }
      throw new ApiError(answer.status, problem);
    }
    if (answer.status === 204) return null;
    if (as === "text") return answer.text();
    if (as === "blob") return answer.blob();
    return answer.json();
  }

  static async createSession(examples) {
    const answer = await fetch(`/v1/sessions?examples=${examples ? "true" : "false"}`, { method: "POST" });
    const body = await answer.json();
    if (!answer.ok) throw new ApiError(answer.status, body);
    return body;
  }

  info() { return this.request(this.base); }
  clips() { return this.request(`${this.base}/clips`).then((list) => list.items); }
  clip(id) { return this.request(`${this.base}/clips/${id}`); }
  deleteClip(id) { return this.request(`${this.base}/clips/${id}`, { method: "DELETE" }); }
  upload(file) {
    const form = new FormData();
    form.append("file", file, file.name);
    return this.request(`${this.base}/clips`, { method: "POST", body: form });
  }
  // The preview reads BVH in the rotations layout: three.js's BVHLoader adds a joint's position
  // channels to its OFFSET, which that layout makes harmless.
  clipBvh(id) { return this.request(`${this.base}/clips/${id}/bvh?layout=rotations`, { as: "text" }); }
  jobs() { return this.request(`${this.base}/jobs`).then((list) => list.items); }
  job(id) { return this.request(`${this.base}/jobs/${id}`); }
  startJob(request) { return this.request(`${this.base}/jobs`, { method: "POST", json: request }); }
  report(id) { return this.request(`${this.base}/jobs/${id}/report`); }
  resultBvh(id) { return this.request(`${this.base}/jobs/${id}/result?layout=rotations`, { as: "text" }); }
  plot(owner, id, kind, fmt = "png") {
    return this.request(`${this.base}/${owner}/${id}/plots/${kind}.${fmt}`, { as: "blob" });
  }
}
