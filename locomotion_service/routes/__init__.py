"""The API's routes, one APIRouter per resource (health, sessions, clips, jobs, plots) and the pages
outside the API (pages); openapi.py holds what they document, responses.py what they answer with."""
