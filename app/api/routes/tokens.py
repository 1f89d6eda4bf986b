"""Operator tokens (admin only): create (the secret is shown once), list, revoke."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from app.api.deps import DB, Admin
from app.api.schemas import PathId, TokenCreated, TokenIn, TokenOut
from app.services import tokens

router = APIRouter(prefix="/tokens", tags=["tokens"])


@router.get("", response_model=list[TokenOut])
def list_tokens(session: DB, _: Admin) -> list[TokenOut]:
    return [TokenOut.model_validate(t) for t in tokens.list_tokens(session=session)]


@router.post("", response_model=TokenCreated, status_code=status.HTTP_201_CREATED)
def create_api_token(body: TokenIn, session: DB, _: Admin) -> TokenCreated:
    row, secret = tokens.add_token(session=session, name=body.name, role=body.role)
    return TokenCreated.model_validate(
        {**TokenOut.model_validate(row).model_dump(), "token": secret}
    )


@router.delete("/{token_id}", status_code=status.HTTP_204_NO_CONTENT)
def revoke_token(token_id: PathId, session: DB, _: Admin) -> Response:
    tokens.revoke_token(session=session, token_id=token_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
