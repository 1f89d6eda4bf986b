"""Operator tokens (admin only): create (the secret is shown once), list, revoke."""

from __future__ import annotations

from fastapi import APIRouter, Response, status
from sqlalchemy import select

from app.api.deps import DB, Admin
from app.api.schemas import PathId, TokenCreated, TokenIn, TokenOut
from app.db.models import ApiToken, utcnow
from app.services.errors import NotFound
from app.services.tokens import create_token

router = APIRouter(prefix="/tokens", tags=["tokens"])


@router.get("", response_model=list[TokenOut])
def list_tokens(session: DB, _: Admin) -> list[ApiToken]:
    return session.scalars(select(ApiToken).order_by(ApiToken.id)).all()


@router.post("", response_model=TokenCreated, status_code=status.HTTP_201_CREATED)
def create_api_token(body: TokenIn, session: DB, _: Admin) -> TokenCreated:
    row, secret = create_token(session, body.name, body.role)
    session.commit()
    return TokenCreated.model_validate(
        {**TokenOut.model_validate(row).model_dump(), "token": secret}
    )


@router.delete("/{token_id}", status_code=status.HTTP_204_NO_CONTENT)
def revoke_token(token_id: PathId, session: DB, _: Admin) -> Response:
    token = session.get(ApiToken, token_id)
    if token is None:
        raise NotFound(f"no token with id {token_id}")
    token.revoked_at = token.revoked_at or utcnow()
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
