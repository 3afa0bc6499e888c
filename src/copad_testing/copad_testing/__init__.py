"""copad_testing: integration-test a stack against the CoPAD nodes (a pytest plugin).

Install the package and the fixtures ``ros_isolation`` and ``ros_client`` are available in every
test (entry point ``pytest11``). See the README section "Testing your stack against CoPAD".
"""
from copad_testing.isolation import (DomainLease, ManagedProcess, ProcessGroup,  # noqa: F401
                                     isolated_env, pid_exists, wait_until)
