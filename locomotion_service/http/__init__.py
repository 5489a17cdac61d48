"""HTTP helpers of the API, below the routes: RFC 9457 problems, downloads (ETag, Range), Idempotency-Key,
request limits (body, headers), methods (405, OPTIONS), media types (415), pagination and rate limits."""
