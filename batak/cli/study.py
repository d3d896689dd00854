"""Study set-up and bookkeeping: init, subjects, allocation, status, unblinding, questionnaire."""

from __future__ import annotations

import getpass
import secrets
from pathlib import Path

import typer
from rich.table import Table
from rich.text import Text

from batak.cli.common import PROTOCOL_HELP, console, db_option, open_db
from batak.errors import BatakError, ConfigError, EngineError, StoreError

subject_app = typer.Typer(help="Subjects: add them from subject files or options, list them.",
                          no_args_is_help=True)


def init(
    protocol: str = typer.Option("wang2021", help=PROTOCOL_HELP),
    seed: int = typer.Option(
        None, help="Seed of the allocation and stimuli (default: random, recorded)."),
    slots: int = typer.Option(6, min=1, max=10_000,
                              help="Allocation slots (subjects) to generate."),
    db: str = db_option(),
) -> None:
    """Create a study from a protocol file: records the protocol, blinding key and allocation."""
    from batak.engine.protocol import load_protocol
    from batak.engine.study import check_seed, create_study

    seed = secrets.randbelow(2**31) if seed is None else check_seed(seed)
    proto = load_protocol(protocol)
    store = open_db(db, create=True)
    if store.study() is not None:
        raise StoreError(f"{store.where} already holds study {store.study().name!r}")
    create_study(store, proto, seed, slots)
    console.print(Text.assemble(
        "Study ", (proto.name, "bold"), f" created in {store.where}: seed {seed}, "
        f"{slots} allocation slots, mapping codes {', '.join(store.mapping_codes())}."))


@subject_app.command("add")
def subject_add(
    code: str = typer.Argument(None, help="Pseudonymous subject code, e.g. S01."),
    file: Path = typer.Option(None, "--file", help="A subject file (subjects/*.toml)."),
    l1: float = typer.Option(None, help="Shoulder-to-deltoid offset |OD|, metres."),
    upper_arm: float = typer.Option(None, help="Upper arm length, metres."),
    forearm: float = typer.Option(None, help="Forearm length, metres."),
    db: str = db_option(),
) -> None:
    """Add a subject with its anthropometrics (from a subject file or options)."""
    source_hash = None
    given = [n for n, v in (("--l1", l1), ("--upper-arm", upper_arm), ("--forearm", forearm))
             if v is not None]
    if file is not None and given:
        raise ConfigError(f"subject add takes lengths from --file or from options, not both "
                          f"({', '.join(given)} given with --file)")
    if file is not None:
        from batak.sim.subject_file import load_subject
        from batak.store import sha256_text

        params = load_subject(file)
        a = params.anthropometrics
        code = code or params.code
        l1, upper_arm, forearm = a.l1_m, a.upper_arm_m, a.forearm_m
        source_hash = sha256_text(file.read_text())
    missing = [n for n, v in (("code", code), ("--l1", l1), ("--upper-arm", upper_arm),
                              ("--forearm", forearm)) if v is None]
    if missing:
        raise ConfigError(f"subject add needs {', '.join(missing)} (or --file)")
    from batak.sim.subject_file import LENGTH_FIELDS
    from batak.tomlread import option

    for name, key, v in (("--l1", "l1_m", l1), ("--upper-arm", "upper_arm_m", upper_arm),
                         ("--forearm", "forearm_m", forearm)):
        option("batak subject add", name, LENGTH_FIELDS[key], v)  # as a subject file's key
    store = open_db(db)
    store.add_subject(code, l1, upper_arm, forearm, source_sha256=source_hash)
    console.print(f"Subject {code} added (L = {upper_arm + forearm:.3f} m).")


@subject_app.command("list")
def subject_list(db: str = db_option()) -> None:
    """List the subjects, their arm lengths and their allocated mapping-code order."""
    store = open_db(db)
    orders = {s.subject_code: ",".join(s.mapping_order) for s in store.allocation()
              if s.subject_code}
    table = Table(title="subjects")
    for col in ("code", "L1 m", "upper arm m", "forearm m", "L m", "order"):
        table.add_column(col)
    for s in store.subjects():
        table.add_row(s.code, f"{s.l1_m:.3f}", f"{s.upper_arm_m:.3f}", f"{s.forearm_m:.3f}",
                      f"{s.upper_arm_m + s.forearm_m:.3f}", orders.get(s.code, "-"))
    console.print(table)


def allocate(
    subject: str = typer.Option(None, help="Claim the next free slot for this subject now."),
    db: str = db_option(),
) -> None:
    """Show the counterbalanced allocation (mapping codes only); optionally claim a slot."""
    store = open_db(db)
    if subject is not None:
        from batak.engine.study import mapping_order

        if subject not in {s.code for s in store.subjects()}:
            raise StoreError(f"unknown subject {subject!r}: add it with 'batak subject add'")
        order = mapping_order(store, subject)
        console.print(f"{subject}: mapping order {' then '.join(order)}")
    table = Table(title="allocation (codes only)")
    for col in ("slot", "order", "subject", "claimed"):
        table.add_column(col)
    for s in store.allocation():
        table.add_row(str(s.slot), " then ".join(s.mapping_order), s.subject_code or "-",
                      s.claimed_at or "-")
    console.print(table)


def status(db: str = db_option()) -> None:
    """Which subject has done what, and what is next."""
    store = open_db(db)
    study = store.study()
    if study is None:
        raise EngineError(f"{store.where} has no study yet: run 'batak init'")
    from batak.engine.protocol import parse_protocol

    sections = [s.name for s in parse_protocol(study.protocol_text).sections]
    trials = store.trials()
    table = Table(title=f"study {study.name} ({store.where})")
    table.add_column("subject")
    for sec in sections:
        table.add_column(sec)
    table.add_column("next")
    notes: list[str] = []
    for subj in store.subjects():
        cells, nxt = [], None
        sessions = store.sessions(subj.code)
        for sec in sections:
            mine = [s for s in sessions if s.section == sec]
            n = int(((trials["subject"] == subj.code) & (trials["section"] == sec)).sum()) \
                if len(trials) else 0
            if any(s.status == "complete" for s in mine):
                cells.append(f"complete ({n} trials)")
            elif any(s.status is None for s in mine):
                cells.append(f"open ({n} trials)")
                nxt = nxt or f"batak resume --subject {subj.code} --section {sec}"
            elif mine:
                last = mine[-1]
                cells.append(f"{last.status} ({n} trials)")
                nxt = nxt or f"batak run --subject {subj.code} --section {sec}"
                notes.append(f"{subj.code} {sec}: session {last.id} was {last.status} at "
                             f"{stopped_at(store, last.id)} on {(last.ended_at or '')[:19]}. "
                             f"It cannot be resumed; 'batak run --subject {subj.code} "
                             f"--section {sec}' starts a new session from trial 1 (the "
                             f"{last.status} one's trials stay in the data).")
            else:
                cells.append("-")
                nxt = nxt or f"batak run --subject {subj.code} --section {sec}"
        table.add_row(subj.code, *cells, nxt or "done")
    console.print(table)
    for note in notes:
        console.print(note, soft_wrap=True)


def stopped_at(store, session_id: str) -> str:
    """Where a session stopped, for a person: 'part 2 (mapping K3) RxnS trial 4'."""
    progress = store.session_progress(session_id)
    where = "its instructions or calibration (no trial yet)"
    for part in progress.parts:
        for test in part.tests:
            if test.next_number > 1:
                mapping = f" (mapping {part.mapping_code})" if part.mapping_code else ""
                where = f"part {part.index}{mapping} {test.name} trial {test.next_number - 1}"
    return where


def unblind(
    reason: str = typer.Option(..., help="Why the study is unblinded (recorded)."),
    who: str = typer.Option(None, help="Who unblinds (default: the login name)."),
    yes: bool = typer.Option(False, "--yes", help="Do not ask for confirmation."),
    db: str = db_option(),
) -> None:
    """Reveal which mapping each code stands for; recorded with who, when and why."""
    who = who or getpass.getuser()
    if not reason.strip():
        raise ConfigError("--reason must say why the study is unblinded")
    store = open_db(db)
    if store.study() is None:
        raise EngineError(f"{store.where} has no study to unblind")
    store.check_seal()  # before asking: an altered key is refused, nothing recorded
    if not yes and not typer.confirm(f"Unblind study {store.study().name!r} as {who}?"):
        raise BatakError("unblinding cancelled; nothing recorded")
    store.record_unblinding(who, reason)
    table = Table(title="mapping key (unblinded)")
    table.add_column("code")
    table.add_column("mapping")
    for code, name in sorted(store.reveal_mapping_key().items()):
        table.add_row(code, name)
    console.print(table)


def questionnaire(
    subject: str = typer.Option(..., help="Subject code."),
    answer: list[str] = typer.Option(None,
                                     help="KEY=TEXT answers (otherwise asked interactively)."),
    db: str = db_option(),
) -> None:
    """Record the post-robot-section questions' answers for a subject."""
    from batak.engine.study import study_protocol

    store = open_db(db)
    protocol, _ = study_protocol(store)
    if subject not in {s.code for s in store.subjects()}:
        raise StoreError(f"unknown subject {subject!r}: add it with 'batak subject add'")
    sessions = [s for s in store.sessions(subject) if s.section == "robot"
                and s.status == "complete"]
    if not sessions:
        raise EngineError(f"subject {subject} has no completed robot section yet")
    given = {}
    for item in answer or []:
        key, sep, text = item.partition("=")
        if not sep or key not in dict(protocol.questions):
            raise ConfigError(f"--answer {item!r}: expected KEY=TEXT with KEY one of "
                              f"{', '.join(k for k, _ in protocol.questions)}")
        given[key] = text
    # Every answer is asked for before any is saved: an end of input or a Ctrl-C at a
    # prompt saves nothing, and the questionnaire can simply be run again.
    answers = {key: given[key] if key in given else typer.prompt(question)
               for key, question in protocol.questions}
    store.add_answers(sessions[-1].id, answers)
    console.print(f"Answers recorded for {subject}.")
