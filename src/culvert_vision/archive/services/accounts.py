"""Accounts, sessions, CSRF tokens and robot API tokens of the archive's web app.

- Passwords: argon2id (argon2-cffi's defaults, rehashed on sign-in when they change).
- Sessions: the cookie carries a random session id and its HMAC under the archive's secret
  (``archive_settings.web_secret``, made on first use); the database keeps only the id's
  sha256, so neither a stolen database nor a forged cookie opens a session. Sessions expire
  (``SESSION_HOURS``) and end at sign-out.
- CSRF: one random token per session, in every form and checked on every state-changing
  request (``hmac.compare_digest``).
- Robot tokens: ``cvr_`` + 32 random bytes, shown once at creation, kept as sha256; they may
  only push run folders.

Everything here talks to the database through the ORM (parameterised queries only).
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.models import ROLES, ApiToken, ArchiveSetting, AuthSession, User
from culvert_vision.errors import MissingExtraError

SESSION_HOURS = 12
SECRET_KEY = "web_secret"
TOKEN_PREFIX = "cvr_"
MIN_PASSWORD = 10
USERNAME_CHARS = set("abcdefghijklmnopqrstuvwxyz0123456789._-@")


def _hasher() -> Any:
    try:
        from argon2 import PasswordHasher
    except ModuleNotFoundError as exc:
        raise MissingExtraError("archive", "the archive's accounts", exc.name) from exc
    return PasswordHasher()


def sha256_hex(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def check_username(username: str) -> str:
    """A username: 1-100 characters of lower-case letters, digits and ``._-@``."""
    u = username.strip().lower()
    if not u or len(u) > 100 or not set(u) <= USERNAME_CHARS:
        raise ArchiveError(
            f"username {username!r}: use 1-100 lower-case letters, digits and . _ - @"
        )
    return u


def check_password(password: str) -> str:
    if len(password) < MIN_PASSWORD:
        raise ArchiveError(f"the password is too short: use at least {MIN_PASSWORD} characters")
    return password


def hash_password(password: str) -> str:
    return str(_hasher().hash(check_password(password)))


def create_user(
    s: Session,
    username: str,
    password: str,
    role: str,
    *,
    group: str | None = None,
    display_name: str | None = None,
) -> User:
    """A new account; refuses an unknown role or a taken name."""
    if role not in ROLES:
        raise ArchiveError(f"role {role!r}: use one of {', '.join(ROLES)}")
    name = check_username(username)
    if s.scalar(select(User.id).where(User.username == name)) is not None:
        raise ArchiveError(f"user {name!r} exists already")
    u = User(
        username=name,
        password_hash=hash_password(password),
        role=role,
        reviewer_group=(group or "").strip() or None,
        display_name=display_name,
    )
    s.add(u)
    s.flush()
    return u


def authenticate(s: Session, username: str, password: str) -> User | None:
    """The user when the password matches (and the account is enabled), else None. Unknown
    names cost the same hashing work as known ones, so timing tells nothing."""
    from argon2.exceptions import InvalidHashError, VerificationError

    ph = _hasher()
    try:
        name = check_username(username)
    except ArchiveError:
        name = ""
    user = s.scalar(select(User).where(User.username == name)) if name else None
    if user is None:
        ph.hash("not-a-user-" + secrets.token_hex(8))
        return None
    try:
        ph.verify(user.password_hash, password)
    except (VerificationError, InvalidHashError):
        return None
    if user.disabled:
        return None
    if ph.check_needs_rehash(user.password_hash):
        user.password_hash = ph.hash(password)
    return user


def server_secret(s: Session) -> bytes:
    """The archive's cookie-signing secret (made and stored on first use)."""
    row = s.get(ArchiveSetting, SECRET_KEY)
    if row is None:
        row = ArchiveSetting(key=SECRET_KEY, value=secrets.token_hex(32))
        s.add(row)
        s.flush()
    return bytes.fromhex(row.value)


def _sign(secret: bytes, sid: str) -> str:
    return hmac.new(secret, sid.encode("ascii"), hashlib.sha256).hexdigest()


@dataclass(frozen=True)
class NewSession:
    cookie: str  # what the browser keeps: "<session id>.<signature>"
    csrf_token: str
    expires_at: datetime


def start_session(
    s: Session, user: User, secret: bytes, *, hours: float = SESSION_HOURS
) -> NewSession:
    """A new session for ``user``; expired sessions of every user are swept on the way."""
    now = datetime.now(UTC)
    s.execute(delete(AuthSession).where(AuthSession.expires_at < now))
    sid = secrets.token_urlsafe(32)
    csrf = secrets.token_urlsafe(32)
    expires = now + timedelta(hours=hours)
    s.add(AuthSession(id=sha256_hex(sid), user_id=user.id, csrf_token=csrf, expires_at=expires))
    s.flush()
    return NewSession(f"{sid}.{_sign(secret, sid)}", csrf, expires)


def session_of_cookie(
    s: Session, cookie: str | None, secret: bytes
) -> tuple[User, AuthSession] | None:
    """The signed-in user and session of a cookie: None when it is absent, badly signed,
    unknown, expired or its account disabled."""
    if not cookie or "." not in cookie or len(cookie) > 200:
        return None
    sid, sig = cookie.rsplit(".", 1)
    if not hmac.compare_digest(sig, _sign(secret, sid)):
        return None
    got = s.execute(  # one query on every request: the session with its user
        select(AuthSession, User)
        .join(User, User.id == AuthSession.user_id)
        .where(AuthSession.id == sha256_hex(sid))
    ).one_or_none()
    if got is None:
        return None
    row, user = got
    if row.expires_at <= datetime.now(UTC) or user.disabled:
        return None
    return user, row


def end_session(s: Session, cookie: str | None) -> None:
    if cookie and "." in cookie:
        s.execute(delete(AuthSession).where(AuthSession.id == sha256_hex(cookie.rsplit(".", 1)[0])))


def csrf_ok(expected: str, given: str | None) -> bool:
    return bool(given) and hmac.compare_digest(expected.encode(), (given or "").encode())


def create_token(s: Session, name: str, created_by: User | None = None) -> tuple[ApiToken, str]:
    """A robot token: (its row, the secret to show once). Only the sha256 is stored."""
    n = name.strip()
    if not n or len(n) > 100:
        raise ArchiveError("a token needs a name of 1-100 characters (the robot's, e.g. spot-01)")
    secret = TOKEN_PREFIX + secrets.token_urlsafe(32)
    row = ApiToken(
        name=n,
        token_hash=sha256_hex(secret),
        prefix=secret[len(TOKEN_PREFIX) : len(TOKEN_PREFIX) + 8],
        role="robot",
        created_by=created_by.id if created_by else None,
    )
    s.add(row)
    s.flush()
    return row, secret


def token_of_secret(s: Session, secret: str | None) -> ApiToken | None:
    """The live (not revoked) token of a bearer secret, its last use noted; else None."""
    if not secret or not secret.startswith(TOKEN_PREFIX) or len(secret) > 200:
        return None
    row = s.scalar(select(ApiToken).where(ApiToken.token_hash == sha256_hex(secret)))
    if row is None or row.revoked_at is not None:
        return None
    row.last_used_at = datetime.now(UTC)
    return row


def revoke_token(s: Session, token_id: int) -> ApiToken:
    row = s.get(ApiToken, token_id)
    if row is None:
        raise ArchiveError(f"no token with id {token_id} (list them with `archive token list`)")
    row.revoked_at = row.revoked_at or datetime.now(UTC)
    return row


def sign_in_wait_s(
    failures: list[float], now: float, *, limit: int = 5, window_s: float = 900.0
) -> float:
    """Seconds until another sign-in may be tried, given the times of the recent failures
    (0 when fewer than ``limit`` fell within ``window_s``). Pure: the app keeps the times."""
    recent = sorted(t for t in failures if now - t < window_s)
    if len(recent) < limit:
        return 0.0
    return max(0.0, recent[-limit] + window_s - now)


class SignInThrottle:
    """Failed sign-ins per (user name, client address), kept by one app: after ``limit``
    failures in ``window_s`` that pair waits (429) until the oldest of them ages out.
    argon2 already makes each guess cost; this bounds how many a client gets."""

    def __init__(self, limit: int = 5, window_s: float = 900.0) -> None:
        import threading

        self.limit, self.window_s = limit, window_s
        self._failures: dict[tuple[str, str], list[float]] = {}
        self._lock = threading.Lock()

    def wait_s(self, key: tuple[str, str], now: float) -> float:
        with self._lock:
            got = [t for t in self._failures.get(key, []) if now - t < self.window_s]
            if got:
                self._failures[key] = got
            else:
                self._failures.pop(key, None)
            return sign_in_wait_s(got, now, limit=self.limit, window_s=self.window_s)

    def failed(self, key: tuple[str, str], now: float) -> None:
        with self._lock:
            self._failures.setdefault(key, []).append(now)

    def succeeded(self, key: tuple[str, str]) -> None:
        with self._lock:
            self._failures.pop(key, None)
