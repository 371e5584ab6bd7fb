"""The import table of docs/architecture.md, checked against every import of every module.

The table ("Folders and what each may import") is parsed as the document explains below it;
every .py file of the workspace's packages and of tools/ros2cli is walked with `ast`, module
level and function level (lazy) imports alike, and each imported module is checked against the
row the file belongs to. A broken rule is reported with the file, the line, the import and the
rule, so the table and the code cannot drift apart. The checker's own tests feed it synthetic
module text with a deliberately wrong import and show that it is caught.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass, field
import fnmatch
import importlib.util
from pathlib import Path, PurePosixPath
import re
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
ARCHITECTURE = REPO / 'docs' / 'architecture.md'
SECTION = '## Folders and what each may import'
WORKSPACE_SRC = 'sbj_ws/src'
ROS2CLI = 'tools/ros2cli'
ROS2CLI_PACKAGE = 'sbj_ros2cli'
KEYWORDS = ('messages', 'everything', 'any sbj package', 'any other sbj package')
# Folders of tests and benchmarks: their own row ("everything"), wherever they are.
TEST_FOLDERS = ('test', 'tests')
BENCHMARK_FOLDERS = ('benchmarks',)


class TableError(ValueError):
    """The import table cannot be read as docs/architecture.md says it is written."""


@dataclass(frozen=True)
class Entry:
    """One module (or keyword) of a cell, with the limits its parentheses put on it."""

    name: str                       # `numpy`, `rosidl_*`, `sbj_sim.plant`, or a KEYWORDS word
    core_only: bool = False         # `pkg` core
    only_in: tuple[str, ...] = ()   # files or folders, relative to the row's package
    only_lazily: bool = False       # only inside functions
    text: str = ''                  # the entry as the table writes it


@dataclass(frozen=True)
class Row:
    """A row of the table: the folders it covers, what they may and must not import."""

    folders: tuple[str, ...]
    may: tuple[Entry, ...]
    must_not: tuple[Entry, ...]
    may_text: str
    must_not_text: str

    @property
    def label(self) -> str:
        return ', '.join(f'`{f}`' for f in self.folders)

    @property
    def allows_everything(self) -> bool:
        return any(e.name == 'everything' for e in self.may)

    @property
    def is_core(self) -> bool:
        """A package's own row (not a file row such as `sbj_planner/*_node.py`)."""
        return len(self.folders) == 1 and '/' not in self.folders[0] \
            and self.folders[0] != ROS2CLI

    def package(self) -> str | None:
        first = self.folders[0]
        if first == ROS2CLI:
            return ROS2CLI_PACKAGE
        if first.rstrip('/') in TEST_FOLDERS + BENCHMARK_FOLDERS:
            return None
        return first.split('/')[0]


@dataclass(frozen=True)
class ImportUse:
    """One module named by an import statement."""

    module: str      # the full dotted name (`sbj_planner.supervisor`)
    line: int
    statement: str   # the statement as written (ast.unparse)
    lazy: bool       # inside a function, or under `if TYPE_CHECKING:`


@dataclass(frozen=True)
class Violation:
    path: str
    line: int
    statement: str
    rule: str

    def __str__(self) -> str:
        return f'{self.path}:{self.line}: `{self.statement}`: {self.rule}'


# --- reading the table ---------------------------------------------------------------------


def table_lines(markdown: str) -> list[str]:
    """Return the table rows (without the header) of the section on imports."""
    if SECTION not in markdown:
        raise TableError(f'docs/architecture.md has no section "{SECTION}"')
    after = markdown.split(SECTION, 1)[1].splitlines()
    rows = list(_leading_table(after))
    if len(rows) < 3 or not re.match(r'^\|\s*-', rows[1]):
        raise TableError(f'the section "{SECTION}" does not start with a table')
    return rows[2:]


def _leading_table(lines: list[str]) -> Iterator[str]:
    started = False
    for line in lines:
        if line.startswith('|'):
            started = True
            yield line
        elif started:
            return
        elif line.strip():
            raise TableError(f'text before the table of "{SECTION}": {line!r}')


def split_top_level(cell: str) -> list[str]:
    """Split a cell at commas and semicolons outside parentheses."""
    items, depth, current = [], 0, ''
    for char in cell:
        depth += (char == '(') - (char == ')')
        if char in ',;' and depth == 0:
            items.append(current.strip())
            current = ''
        else:
            current += char
    items.append(current.strip())
    return [item for item in items if item]


def parse_item(item: str, where: str) -> list[Entry]:
    """Parse one item of a cell: backticked names or a keyword, then an optional note."""
    outside, _, note = item.partition('(')
    note = note.rsplit(')', 1)[0] if note else ''
    only_in: tuple[str, ...] = ()
    only_lazily = False
    if note.startswith('only in '):
        only_in = tuple(re.findall(r'`([^`]+)`', note.split(':', 1)[0]))
        if not only_in:
            raise TableError(f'{where}: "(only in ...)" names no backticked file: {item!r}')
    elif note.startswith('only inside functions'):
        only_lazily = True
    outside = outside.strip()
    names = re.findall(r'`([^`]+)`(\s+core\b)?', outside)
    rest = re.sub(r'`[^`]+`(\s+core\b)?', ' ', outside)
    rest = ' '.join(word for word in rest.split() if word != 'and')
    if names and rest:
        raise TableError(f'{where}: words beside the backticked names in {item!r}: {rest!r} '
                         '(put what is for people in parentheses)')
    if not names:
        if rest not in KEYWORDS:
            raise TableError(f'{where}: {item!r} is neither a backticked module nor one of '
                             f'{", ".join(KEYWORDS)}')
        return [Entry(rest, only_in=only_in, only_lazily=only_lazily, text=item)]
    return [Entry(name, core_only=bool(core), only_in=only_in, only_lazily=only_lazily,
                  text=item) for name, core in names]


def parse_table(markdown: str) -> list[Row]:
    rows = []
    for line in table_lines(markdown):
        cells = [cell.strip() for cell in line.strip().strip('|').split('|')]
        if len(cells) != 3:
            raise TableError(f'a row of the import table has {len(cells)} cells, not 3: {line}')
        folder_cell, may_cell, must_not_cell = cells
        folders = tuple(re.findall(r'`([^`]+)`', folder_cell.split('(')[0]))
        if not folders:
            raise TableError(f'a row of the import table names no backticked folder: {line}')
        where = f'import table, row {", ".join(folders)}'
        may = [e for item in split_top_level(may_cell) for e in parse_item(item, where)]
        must_not = [e for item in split_top_level(must_not_cell) for e in parse_item(item, where)]
        if any(e.only_in or e.only_lazily for e in must_not):
            raise TableError(f'{where}: "only" has no meaning in "must not import"')
        rows.append(Row(folders, tuple(may), tuple(must_not), may_cell, must_not_cell))
    return rows


# --- the workspace ---------------------------------------------------------------------------


@dataclass
class Workspace:
    """The packages of the repository, their Python modules and the table's rows."""

    root: Path
    rows: list[Row]
    packages: set[str] = field(default_factory=set)
    modules: dict[str, str] = field(default_factory=dict)   # dotted name -> repo path

    def __post_init__(self) -> None:
        src = self.root / WORKSPACE_SRC
        self.packages = {p.name for p in src.iterdir() if (p / 'package.xml').exists()}
        self.packages.add(ROS2CLI_PACKAGE)
        for package in self.packages:
            folder = self._package_folder(package)
            for path in sorted(folder.rglob('*.py')) if folder.is_dir() else []:
                parts = list(path.relative_to(folder.parent).with_suffix('').parts)
                if parts[-1] == '__init__':
                    parts.pop()
                self.modules['.'.join(parts)] = path.relative_to(self.root).as_posix()

    def _package_folder(self, package: str) -> Path:
        if package == ROS2CLI_PACKAGE:
            return self.root / ROS2CLI / ROS2CLI_PACKAGE
        return self.root / WORKSPACE_SRC / package / package

    def source_files(self) -> list[str]:
        """Every .py file of the packages and of tools/ros2cli, but tests and setup.py."""
        found = []
        for base in [self.root / WORKSPACE_SRC, self.root / ROS2CLI]:
            for path in sorted(base.rglob('*.py')):
                relative = path.relative_to(self.root).as_posix()
                parts = PurePosixPath(relative).parts
                if path.name == 'setup.py' or any(p in TEST_FOLDERS for p in parts) \
                        or '__pycache__' in parts:
                    continue
                found.append(relative)
        return found

    def row_of(self, path: str) -> Row:
        """Return the row a file belongs to: test or benchmark folder, file row, package row."""
        parts = PurePosixPath(path).parts
        special = [r for r in self.rows
                   if any(f.rstrip('/') in parts for f in r.folders
                          if f.rstrip('/') in TEST_FOLDERS + BENCHMARK_FOLDERS)]
        if special:
            return special[0]
        package, inner = self.package_and_inner_path(path)
        file_rows = [r for r in self.rows for f in r.folders
                     if '/' in f and f != ROS2CLI and f.split('/', 1)[0] == package
                     and fnmatch.fnmatch(inner, f.split('/', 1)[1])]
        if len(file_rows) > 1:
            raise TableError(f'{path} matches more than one row: '
                             f'{", ".join(r.label for r in file_rows)}')
        if file_rows:
            return file_rows[0]
        for row in self.rows:
            if (row.is_core and row.folders[0] == package) or \
                    (package == ROS2CLI_PACKAGE and row.folders[0] == ROS2CLI):
                return row
        raise TableError(f'{path}: no row of the import table covers it (add one)')

    def package_and_inner_path(self, path: str) -> tuple[str, str]:
        """Return (package, path inside its Python package folder) of a repository file."""
        parts = PurePosixPath(path).parts
        if path.startswith(ROS2CLI + '/'):
            return ROS2CLI_PACKAGE, '/'.join(parts[3:])
        package = parts[2]
        inner = parts[4:] if len(parts) > 4 and parts[3] == package else parts[3:]
        return package, '/'.join(inner)


# --- the walk --------------------------------------------------------------------------------


def imports_of(source: str, package_of_file: str) -> list[ImportUse]:
    """Every import of a module's text, with whether it runs only inside a function."""
    tree = ast.parse(source)
    uses: list[ImportUse] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            child_lazy = lazy or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef |
                                            ast.Lambda) or _is_type_checking_block(child)
            if isinstance(child, ast.Import):
                for alias in child.names:
                    uses.append(ImportUse(alias.name, child.lineno, ast.unparse(child), lazy))
            elif isinstance(child, ast.ImportFrom):
                base = _absolute(child, package_of_file)
                for alias in child.names:
                    # `from pkg import sub` may name a submodule: the checker looks both up.
                    module = f'{base}.{alias.name}' if alias.name != '*' else base
                    uses.append(ImportUse(module, child.lineno, ast.unparse(child), lazy))
            visit(child, child_lazy)

    visit(tree, False)
    return uses


def _is_type_checking_block(node: ast.AST) -> bool:
    if not isinstance(node, ast.If):
        return False
    test = node.test
    return (isinstance(test, ast.Name) and test.id == 'TYPE_CHECKING') or \
        (isinstance(test, ast.Attribute) and test.attr == 'TYPE_CHECKING')


def _absolute(node: ast.ImportFrom, package_of_file: str) -> str:
    if node.level == 0:
        return node.module or ''
    parts = package_of_file.split('.')
    base = parts[:len(parts) - node.level + 1]
    return '.'.join(base + ([node.module] if node.module else []))


# --- the check -------------------------------------------------------------------------------


def is_message_package(name: str) -> bool:
    """A ROS interface package: one with a msg, srv or action subpackage."""
    if name.endswith(('_msgs', '_srvs', '_interfaces')):
        return True
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return False
    locations = list(spec.submodule_search_locations or []) if spec else []
    return any((Path(loc) / sub).is_dir() for loc in locations for sub in ('msg', 'srv',
                                                                             'action'))


class Checker:
    """Check imports against the table's rows."""

    def __init__(self, workspace: Workspace) -> None:
        self.ws = workspace

    def module_file(self, module: str) -> str | None:
        """The repository file of a workspace module, or of its nearest package."""
        parts = module.split('.')
        while parts:
            name = '.'.join(parts)
            if name in self.ws.modules:
                return self.ws.modules[name]
            parts.pop()
        return None

    def workspace_module(self, module: str) -> str:
        """`pkg.name` if that is a module of the workspace, else its parent (a name in it)."""
        if module in self.ws.modules or module.split('.')[0] not in self.ws.packages:
            return module
        parent = module.rsplit('.', 1)[0]
        return parent if '.' in module else module

    def matches(self, entry: Entry, module: str, own_package: str | None) -> bool:
        top = module.split('.')[0]
        if entry.name == 'messages':
            return is_message_package(top)
        if entry.name in ('any sbj package', 'any other sbj package'):
            return top in self.ws.packages and top != own_package
        if entry.name == 'everything':
            return True
        if '*' in entry.name:
            return fnmatch.fnmatch(top, entry.name)
        if not (module == entry.name or module.startswith(entry.name + '.')):
            return False
        if entry.core_only:
            target = self.module_file(module)
            return target is None or self.ws.row_of(target).is_core
        return True

    def limits_hold(self, entry: Entry, use: ImportUse, path: str) -> str | None:
        """Return why an entry's "only" does not admit this import, or None."""
        if entry.only_lazily and not use.lazy:
            return (f'the table allows `{entry.name}` here only inside functions '
                    f'("{entry.text}"), this import is at module level')
        if entry.only_in:
            _, inner = self.ws.package_and_inner_path(path)
            if not any(inner == o or (o.endswith('/') and inner.startswith(o))
                       or fnmatch.fnmatch(inner, o) for o in entry.only_in):
                return (f'the table allows `{entry.name}` here only in '
                        f'{", ".join(entry.only_in)} ("{entry.text}")')
        return None

    def check_use(self, use: ImportUse, path: str) -> Violation | None:
        row = self.ws.row_of(path)
        own = row.package()
        module = self.workspace_module(use.module)
        top = module.split('.')[0]

        def broken(rule: str) -> Violation:
            return Violation(path, use.line, use.statement, rule)

        if top in sys.stdlib_module_names or top == '__future__':
            return None
        if own is not None and top == own:
            target = self.module_file(module)
            if row.is_core and target is not None and not self.ws.row_of(target).is_core:
                return broken(f'a core module of {row.label} imports `{module}`, a module '
                              f'of the row {self.ws.row_of(target).label}: the core never '
                              'imports its nodes')
            return None
        if row.allows_everything:
            return None
        for entry in row.must_not:
            if self.matches(entry, module, own):
                return broken(f'row {row.label} must not import "{entry.text}" '
                              f'(must not import: {row.must_not_text})')
        refusals = []
        for entry in row.may:
            if self.matches(entry, module, own):
                refusal = self.limits_hold(entry, use, path)
                if refusal is None:
                    return None
                refusals.append(refusal)
        if refusals:
            return broken(f'row {row.label}: ' + '; '.join(refusals))
        return broken(f'`{module}` is not among what row {row.label} may import '
                      f'({row.may_text}); add it to the table if it belongs there')

    def check_source(self, source: str, path: str) -> list[Violation]:
        package, inner = self.ws.package_and_inner_path(path)
        dotted = '.'.join([package, *PurePosixPath(inner).with_suffix('').parts[:-1]])
        found: dict[tuple[int, str], Violation] = {}
        for use in imports_of(source, dotted):
            violation = self.check_use(use, path)
            if violation is not None:   # one report a statement and rule, not one a name
                found.setdefault((violation.line, violation.rule), violation)
        return list(found.values())


# --- the tests -------------------------------------------------------------------------------


@pytest.fixture(scope='module')
def checker() -> Checker:
    return Checker(Workspace(REPO, parse_table(ARCHITECTURE.read_text(encoding='utf-8'))))


def test_every_import_of_every_module_keeps_the_table(checker: Checker) -> None:
    files = checker.ws.source_files()
    assert len(files) > 100, f'only {len(files)} files found: is the walk looking elsewhere?'
    violations = []
    for path in files:
        source = (REPO / path).read_text(encoding='utf-8')
        violations += checker.check_source(source, path)
    assert not violations, 'imports that break docs/architecture.md\'s import table:\n' + \
        '\n'.join(str(v) for v in violations)


def test_every_row_of_the_table_covers_files(checker: Checker) -> None:
    used = {id(checker.ws.row_of(path)) for path in checker.ws.source_files()}
    unused = [row.label for row in checker.ws.rows
              if id(row) not in used and not row.allows_everything]
    assert not unused, f'rows of the import table that cover no file: {unused}'


@pytest.mark.parametrize(('path', 'source', 'rule'), [
    # The deliberately wrong imports: each must be caught, naming file, line, import and rule.
    ('sbj_ws/src/sbj_model/sbj_model/model.py', '"""Doc."""\nimport rclpy\n',
     'row `sbj_model` must not import "`rclpy`"'),
    ('sbj_ws/src/sbj_model/sbj_model/model.py', 'def f():\n    from sensor_msgs.msg import X\n',
     'row `sbj_model` must not import "messages"'),
    ('sbj_ws/src/sbj_model/sbj_model/model.py', 'import rosidl_runtime_py\n',
     'must not import "`rosidl_*`"'),
    ('sbj_ws/src/sbj_model/sbj_model/model.py', 'import sbj_interfaces.msg\n',
     'row `sbj_model` must not import "messages"'),
    ('sbj_ws/src/sbj_driver/sbj_driver/controller.py', 'import sbj_planner\n',
     'row `sbj_driver` must not import "`sbj_planner`"'),
    ('sbj_ws/src/sbj_driver/sbj_driver/controller.py', 'from sbj_sim.plant import Plant\n',
     'only in emulator/'),
    ('sbj_ws/src/sbj_driver/sbj_driver/controller.py', 'from sbj_sim import closed_loop\n',
     '`sbj_sim.closed_loop` is not among what row `sbj_driver` may import'),
    ('sbj_ws/src/sbj_sim/sbj_sim/closed_loop.py', 'from sbj_planner import commander_node\n',
     '`sbj_planner.commander_node` is not among what row `sbj_sim` may import'),
    ('sbj_ws/src/sbj_planner/sbj_planner/supervisor.py',
     'from sbj_planner.table_server import main\n', 'the core never imports its nodes'),
    ('sbj_ws/src/sbj_model/sbj_model/model.py', 'def plot():\n    import matplotlib\n',
     'only in plot_nominal.py'),
    ('sbj_ws/src/sbj_analysis/sbj_analysis/nominal.py', 'import sbj_model\n',
     'only inside functions'),
    ('tools/ros2cli/sbj_ros2cli/topic.py', 'from sbj_ros.qos import STATE_QOS\n',
     'row `tools/ros2cli` must not import "any sbj package"'),
    ('sbj_ws/src/sbj_ros/sbj_ros/qos.py', 'import pandas\n',
     '`pandas` is not among what row `sbj_ros` may import'),
])
def test_a_wrong_import_is_caught_and_named(checker: Checker, path: str, source: str,
                                            rule: str) -> None:
    violations = checker.check_source(source, path)
    assert len(violations) == 1, violations
    text = str(violations[0])
    line = source.count('\n', 0, source.index('import')) + 1
    assert text.startswith(f'{path}:{line}: `'), text
    assert rule in text, text


@pytest.mark.parametrize(('path', 'source'), [
    ('sbj_ws/src/sbj_model/sbj_model/plot_nominal.py', 'import matplotlib.pyplot as plt\n'),
    ('sbj_ws/src/sbj_analysis/sbj_analysis/nominal.py', 'def f():\n    import sbj_model\n'),
    ('sbj_ws/src/sbj_driver/sbj_driver/emulator/plant_world.py', 'from sbj_sim.plant import P\n'),
    ('sbj_ws/src/sbj_sim/sbj_sim/sim_node.py', 'from sbj_sim.closed_loop import OfflineLoop\n'),
    ('sbj_ws/src/sbj_planner/sbj_planner/commander_node.py',
     'from sbj_planner.supervisor import JugglingSupervisor\nimport trajectory_msgs.msg\n'),
    ('sbj_ws/src/sbj_bringup/sbj_bringup/demo.py', 'import sbj_driver\nimport rclpy\n'),
    ('sbj_ws/src/sbj_sim/benchmarks/bench_x.py', 'import sbj_driver\n'),
])
def test_an_allowed_import_passes(checker: Checker, path: str, source: str) -> None:
    assert checker.check_source(source, path) == []


@pytest.mark.parametrize(('cell', 'message'), [
    ('`numpy`, numerics', 'is neither a backticked module nor one of'),
    ('`numpy` for arrays', 'words beside the backticked names'),
    ('`numpy` (only in the plots)', 'names no backticked file'),
])
def test_a_table_cell_the_checker_cannot_read_is_an_error(cell: str, message: str) -> None:
    table = f'{SECTION}\n\n| folder | may import | must not import |\n|---|---|---|\n' \
            f'| `sbj_model` | {cell} | `rclpy` |\n'
    with pytest.raises(TableError, match=message):
        parse_table(table)


# The AST walk sees each module's own imports; this sees what they pull in at run time, so a
# pure package cannot reach rclpy through a third-party module either.
PURE_ROWS = ['sbj_model', 'sbj_planner', 'sbj_sim', 'sbj_analysis']


@pytest.mark.parametrize('package', PURE_ROWS)
def test_a_pure_core_pulls_in_no_ros_at_run_time(checker: Checker, package: str) -> None:
    row = next(r for r in checker.ws.rows if r.folders == (package,))
    modules = sorted(name for name, path in checker.ws.modules.items()
                     if name.startswith(package) and checker.ws.row_of(path) is row
                     and not name.endswith('__main__'))
    code = (
        'import importlib, sys\n'
        f'for name in {modules!r}:\n'
        '    importlib.import_module(name)\n'
        'tops = {n.split(".")[0] for n in sys.modules}\n'
        'bad = sorted(t for t in tops if t == "rclpy" or t.startswith("rosidl_")\n'
        '             or t.endswith(("_msgs", "_srvs", "_interfaces")))\n'
        'print(bad); sys.exit(1 if bad else 0)\n'
    )
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=240)
    assert result.returncode == 0, \
        f'{package} pulls in ROS modules at run time: {result.stdout}{result.stderr}'
