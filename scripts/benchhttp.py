"""The HTTP calls the bench scripts share (standard library only): a JSON GET
and a submission upload through `POST /api/v1/submissions`."""
import io
import json
import urllib.request


def get(url, token=None):
    """The JSON at `url`; with `token`, as its owner (a private submission shows only to its owner)."""
    req = urllib.request.Request(url)
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    with urllib.request.urlopen(req) as r:
        return json.loads(r.read())


def post_submission(base, token, meta, archive, filename="r.zip"):
    """Uploads `archive` (zip bytes, or a module's) with `meta` as a multipart form; returns the submission's id."""
    boundary = "mapbenchbench"
    body = io.BytesIO()
    for name, value, ctype, fname in (("meta", json.dumps(meta).encode(), "application/json", None),
                                      ("archive", archive, "application/zip", filename)):
        body.write(f"--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"".encode())
        if fname:
            body.write(f"; filename=\"{fname}\"".encode())
        body.write(f"\r\nContent-Type: {ctype}\r\n\r\n".encode())
        body.write(value)
        body.write(b"\r\n")
    body.write(f"--{boundary}--\r\n".encode())
    req = urllib.request.Request(base + "/api/v1/submissions", data=body.getvalue(), method="POST")
    req.add_header("Content-Type", f"multipart/form-data; boundary={boundary}")
    req.add_header("Authorization", f"Bearer {token}")
    with urllib.request.urlopen(req) as r:
        return json.loads(r.read())["id"]
