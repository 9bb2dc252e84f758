"""``brass token create|list|revoke``: API tokens (admins only; the token of ``brass up``
is an admin token)."""

from __future__ import annotations

import argparse
from typing import Any

from ._client import Client

SCOPES = ("call", "load", "dataset-read", "dataset-write", "admin")


def add_parser(sub: Any) -> None:
    token = sub.add_parser("token", help="create, list or revoke API tokens")
    verbs = token.add_subparsers(dest="verb", required=True)
    create = verbs.add_parser("create", help="create a token (printed once)")
    create.add_argument("name", help="who the token is for (a robot, a person, a service)")
    create.add_argument("--scope", action="append", choices=SCOPES, default=None,
                        help="what it may do (repeatable; default: call, dataset-read)")
    create.add_argument("--owns", action="append", default=[], metavar="NAMESPACE",
                        help="a namespace it owns (repeatable)")
    verbs.add_parser("list", help="ids, names and scopes of all tokens")
    revoke = verbs.add_parser("revoke", help="revoke a token by its id")
    revoke.add_argument("token_id")
    token.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    with Client(args.url) as client:
        if args.verb == "create":
            body = {"name": args.name, "owns": args.owns,
                    "scopes": args.scope or ["call", "dataset-read"]}
            made = client._send("POST", "/v1/tokens", json=body).json()
            print(made["token"])
            print(f"id {made['id']}: {made['name']}, scopes {', '.join(made['scopes'])}"
                  + (f", owns {', '.join(made['owns'])}" if made["owns"] else "")
                  + "  (the token is shown only now)")
        elif args.verb == "list":
            for record in client.get_json("/v1/tokens")["tokens"]:
                print(f"{record['id']}  {record['name']:24s} {', '.join(record['scopes'])}")
        else:
            revoked = client._send("DELETE", f"/v1/tokens/{args.token_id}").json()["revoked"]
            print(f"revoked {revoked['id']} ({revoked['name']})")
    return 0
