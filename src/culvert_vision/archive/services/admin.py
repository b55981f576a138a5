"""What an admin does to accounts and robot tokens, for the admin page and ``/api/admin/``:
list, create, change a role or reviewer group, disable and enable, reset a password, create
and revoke tokens; every change written to the audit log in the same transaction.

Rules: only admins get here (the routes check); an admin cannot take their own admin role
away or disable themselves, and the last enabled admin stays one, so the archive always has
someone who can manage it. Disabling an account or resetting its password ends its sessions;
its reviews stay. Secrets (passwords, token values) never reach the audit log.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from culvert_vision.archive.errors import ArchiveError, NotFound
from culvert_vision.archive.models import ROLES, ApiToken, AuditEntry, AuthSession, User
from culvert_vision.archive.services import accounts
from culvert_vision.archive.services.reviews import lock_review_writes

MAX_GROUP = 50
MAX_DISPLAY = 200
AUDIT_ROWS = 100


class AdminRefused(ArchiveError):
    """A change that would leave the archive without an admin, or lock the admin out."""


def audit(s: Session, actor: User | None, action: str, target: str, **detail: Any) -> AuditEntry:
    """Record one change (``actor`` None: the command line on the server)."""
    row = AuditEntry(
        actor_id=actor.id if actor else None,
        actor_name=actor.username if actor else "cli",
        action=action,
        target=target,
        detail=detail,
    )
    s.add(row)
    return row


def _iso(t: datetime | None) -> str | None:
    return t.isoformat() if t else None


def user_json(u: User) -> dict[str, Any]:
    return {
        "id": u.id,
        "username": u.username,
        "display_name": u.display_name,
        "role": u.role,
        "group": u.reviewer_group,
        "disabled": u.disabled,
        "created_at": _iso(u.created_at),
    }


def token_json(t: ApiToken) -> dict[str, Any]:
    return {
        "id": t.id,
        "name": t.name,
        "prefix": accounts.TOKEN_PREFIX + t.prefix,
        "role": t.role,
        "created_at": _iso(t.created_at),
        "last_used_at": _iso(t.last_used_at),
        "revoked_at": _iso(t.revoked_at),
    }


def audit_json(a: AuditEntry) -> dict[str, Any]:
    return {
        "id": a.id,
        "at": _iso(a.at),
        "actor": a.actor_name,
        "action": a.action,
        "target": a.target,
        "detail": a.detail,
    }


def list_users(s: Session) -> list[dict[str, Any]]:
    return [user_json(u) for u in s.scalars(select(User).order_by(User.username))]


def list_tokens(s: Session) -> list[dict[str, Any]]:
    return [token_json(t) for t in s.scalars(select(ApiToken).order_by(ApiToken.id))]


def recent_audit(s: Session, limit: int = AUDIT_ROWS) -> list[dict[str, Any]]:
    q = select(AuditEntry).order_by(AuditEntry.id.desc()).limit(limit)
    return [audit_json(a) for a in s.scalars(q)]


def get_user(s: Session, user_id: int) -> User:
    u = s.get(User, user_id)
    if u is None:
        raise NotFound(f"no user with id {user_id}")
    return u


def check_role(role: Any) -> str:
    if role not in ROLES:
        raise ArchiveError(f"role {role!r}: use one of {', '.join(ROLES)}")
    return str(role)


def check_group(group: Any) -> str | None:
    """A reviewer group (the paper's NAE, SME): up to 50 characters; blank is none."""
    if group is None:
        return None
    if not isinstance(group, str):
        raise ArchiveError("the reviewer group must be text (e.g. NAE, SME) or empty")
    g = group.strip()
    if len(g) > MAX_GROUP:
        raise ArchiveError(f"reviewer group {g[:60]!r}…: at most {MAX_GROUP} characters")
    return g or None


def check_display_name(name: Any) -> str | None:
    if name is None:
        return None
    if not isinstance(name, str) or len(name.strip()) > MAX_DISPLAY:
        raise ArchiveError(f"the display name must be text of at most {MAX_DISPLAY} characters")
    return name.strip() or None


def _other_enabled_admins(s: Session, user: User) -> int:
    q = select(func.count()).where(
        User.role == "admin", User.disabled.is_(False), User.id != user.id
    )
    return int(s.scalar(q) or 0)


def keep_an_admin(s: Session, actor: User, target: User, role: str, disabled: bool) -> None:
    """Refuse a change that takes the actor's own admin rights or the last admin's away."""
    stays_admin = role == "admin" and not disabled
    if target.role != "admin" or target.disabled or stays_admin:
        return
    if target.id == actor.id:
        what = "disable your own account" if disabled else "remove your own admin role"
        raise AdminRefused(f"you cannot {what}: another admin has to do that")
    if _other_enabled_admins(s, target) == 0:
        raise AdminRefused(f"{target.username} is the last enabled admin: make another admin first")


def end_sessions(s: Session, user: User, keep: str | None = None) -> int:
    """End a user's sessions (but ``keep``, the caller's own session id hash)."""
    q = delete(AuthSession).where(AuthSession.user_id == user.id)
    if keep is not None:
        q = q.where(AuthSession.id != keep)
    return int(getattr(s.execute(q), "rowcount", 0) or 0)


def add_user(
    s: Session,
    actor: User | None,
    username: str,
    password: str,
    role: str,
    *,
    group: str | None = None,
    display_name: str | None = None,
) -> User:
    u = accounts.create_user(
        s,
        username,
        password,
        check_role(role),
        group=check_group(group),
        display_name=check_display_name(display_name),
    )
    audit(s, actor, "user.create", f"user:{u.username}", role=u.role, group=u.reviewer_group)
    return u


_UNSET: Any = object()


def change_user(
    s: Session,
    actor: User,
    user_id: int,
    *,
    role: str | None = None,
    group: Any = _UNSET,
    display_name: Any = _UNSET,
) -> User:
    """Change a role, reviewer group or display name (what is given); audited as a diff."""
    u = get_user(s, user_id)
    new_role = check_role(role) if role is not None else u.role
    keep_an_admin(s, actor, u, new_role, u.disabled)
    diff: dict[str, Any] = {}
    if new_role != u.role:
        diff["role"] = [u.role, new_role]
        u.role = new_role
    if group is not _UNSET:
        g = check_group(group)
        if g != u.reviewer_group:
            lock_review_writes(s)  # the group's sums move: the review writers' order
            diff["group"] = [u.reviewer_group, g]
            u.reviewer_group = g
    if display_name is not _UNSET:
        d = check_display_name(display_name)
        if d != u.display_name:
            diff["display_name"] = [u.display_name, d]
            u.display_name = d
    if diff:
        audit(s, actor, "user.change", f"user:{u.username}", **diff)
    return u


def set_disabled(s: Session, actor: User | None, user_id: int, disabled: bool) -> User:
    """Disable (its sessions end at once, its reviews stay) or enable an account."""
    u = get_user(s, user_id)
    if actor is not None:
        keep_an_admin(s, actor, u, u.role, disabled)
    elif disabled and u.role == "admin" and _other_enabled_admins(s, u) == 0:
        raise AdminRefused(f"{u.username} is the last enabled admin: make another admin first")
    if u.disabled != disabled:
        u.disabled = disabled
        ended = end_sessions(s, u) if disabled else 0
        audit(
            s,
            actor,
            "user.disable" if disabled else "user.enable",
            f"user:{u.username}",
            **({"sessions_ended": ended} if disabled else {}),
        )
    return u


def reset_password(
    s: Session, actor: User, user_id: int, password: str, keep_session: str | None = None
) -> User:
    """A new password; the account's other sessions end (whoever had it is signed out)."""
    u = get_user(s, user_id)
    u.password_hash = accounts.hash_password(password)
    ended = end_sessions(s, u, keep_session if u.id == actor.id else None)
    audit(s, actor, "user.password", f"user:{u.username}", sessions_ended=ended)
    return u


def add_token(s: Session, actor: User | None, name: str) -> tuple[ApiToken, str]:
    """A robot token: its row and the secret, which is shown once and never stored."""
    row, secret = accounts.create_token(s, name, actor)
    audit(s, actor, "token.create", f"token:{row.id}", name=row.name, prefix=row.prefix)
    return row, secret


def revoke(s: Session, actor: User | None, token_id: int) -> ApiToken:
    row = s.get(ApiToken, token_id)
    if row is None:
        raise NotFound(f"no token with id {token_id}")
    if row.revoked_at is None:
        row.revoked_at = datetime.now(UTC)
        audit(s, actor, "token.revoke", f"token:{row.id}", name=row.name)
    return row
