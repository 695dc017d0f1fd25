"""Link budget: exact frame bits and times equal FACTS.md's figures; the CLI refuses rates
the link cannot carry."""

from __future__ import annotations

import pytest

from firmware_protocol.errors import LinkBudgetError, ProtocolError
from firmware_protocol.link_budget import (
    can_frame_bits,
    can_frame_phase_bits,
    can_frame_time_s,
    check_rate,
    cyclic_budget,
    uart_frame_time_s,
)
from tools.main import main


@pytest.mark.parametrize("n", range(9))
def test_classic_bits_formula(n):
    assert can_frame_bits(n, worst_case_stuffing=False) == 47 + 8 * n
    assert can_frame_bits(n) == 47 + 8 * n + (34 + 8 * n - 1) // 4


def test_linux_can_frame_bits_values():
    # include/linux/can/length.h: CAN FD SFF, 8 bytes: 22 + 64 + 28 + 9 + 3 = 126 bits,
    # worst-case stuffing + (22 + 64 - 1) // 4 = 21.
    assert can_frame_bits(8, fd=True, worst_case_stuffing=False) == 126
    assert can_frame_bits(8, fd=True) == 147
    assert can_frame_bits(64, fd=True, worst_case_stuffing=False) == 22 + 512 + 33 + 12
    assert can_frame_phase_bits(8, fd=True, worst_case_stuffing=False) == (30, 96)
    assert can_frame_phase_bits(8, fd=True, brs=False) == (147, 0)


def test_facts_classic_can_1mbit():
    us = 1e6
    assert can_frame_time_s(8, worst_case_stuffing=False) * us == pytest.approx(111)
    assert can_frame_time_s(8) * us == pytest.approx(135)
    nominal = cyclic_budget("can", 1000)
    assert nominal.max_rate_nominal_hz == pytest.approx(4505, abs=1)  # FACTS: 4.5 kHz
    assert nominal.max_rate_hz == pytest.approx(3704, abs=1)  # FACTS: 3.7 kHz
    assert nominal.cycle_s * us == pytest.approx(270)


def test_facts_can_fd_1m_5m():
    us = 1e6
    t = lambda n, w: can_frame_time_s(n, fd=True, data_bitrate=5e6,  # noqa: E731
                                      worst_case_stuffing=w) * us
    assert round(t(8, False)) == 49 and round(t(8, True)) == 57
    assert round(t(16, False)) == 62 and round(t(16, True)) == 73
    b8 = cyclic_budget("canfd", 1000)
    assert b8.max_rate_nominal_hz / 1e3 == pytest.approx(10.2, abs=0.05)
    assert b8.max_rate_hz / 1e3 == pytest.approx(8.8, abs=0.05)
    b16 = cyclic_budget("canfd", 1000, command_bytes=16, telemetry_bytes=16)
    assert b16.max_rate_nominal_hz / 1e3 == pytest.approx(8.1, abs=0.05)
    assert b16.max_rate_hz / 1e3 == pytest.approx(6.9, abs=0.05)


def test_facts_uart():
    assert uart_frame_time_s(20, 3e6) * 1e6 == pytest.approx(66.7, abs=0.05)
    assert uart_frame_time_s(20, 1e6) * 1e6 == pytest.approx(200)
    # Our cyclic frames are 14 bytes framed (8 payload + type + node + CRC + COBS + 0x00).
    b = cyclic_budget("uart", 10_000, baud=3e6)
    assert b.command_bytes == b.telemetry_bytes == 14
    assert b.cycle_s * 1e6 == pytest.approx(46.67, abs=0.01)
    assert b.utilisation == pytest.approx(0.4667, abs=1e-3)
    assert not b.shared_medium
    # At 1 Mbaud the full-duplex link still carries 1 kHz but not 10 kHz.
    assert cyclic_budget("uart", 1000, baud=1e6).fits
    assert not cyclic_budget("uart", 10_000, baud=1e6).fits


def test_rates_the_project_needs():
    check_rate("can", 1000)
    check_rate("can", 2000)
    with pytest.raises(LinkBudgetError):
        check_rate("can", 4000)  # 4 kHz needs 1.08x the bus at worst-case stuffing
    check_rate("canfd", 4000)
    with pytest.raises(LinkBudgetError):
        check_rate("canfd", 10_000)  # 1M/5M carries 8.8 kHz worst case
    check_rate("canfd", 10_000, data_bitrate=8e6)
    check_rate("uart", 10_000, baud=3e6)
    # Two motors on one classic bus at 2 kHz: 2 x 270 us = 540 us > 500 us.
    with pytest.raises(LinkBudgetError):
        check_rate("can", 2000, nodes=2)


def test_check_rate_message_contains_the_budget():
    with pytest.raises(LinkBudgetError) as info:
        check_rate("can", 4000, bitrate=1e6)
    text = str(info.value)
    assert isinstance(info.value, ProtocolError)
    assert text.startswith("4000 Hz cannot be carried on this link. classic CAN 1 Mbit/s")
    assert "270.0 us worst case" in text and "108.0%" in text and "3704 Hz" in text


def test_budget_argument_errors():
    with pytest.raises(LinkBudgetError, match="unknown link 'ethercat'"):
        cyclic_budget("ethercat", 1000)
    with pytest.raises(LinkBudgetError, match="rate_hz must be > 0"):
        cyclic_budget("can", 0)
    with pytest.raises(LinkBudgetError, match="classic CAN carries 0..8 bytes"):
        cyclic_budget("can", 1000, command_bytes=12)
    with pytest.raises(TypeError):
        check_rate("can", 1000, baudrate=1e6)  # misspelled option is not ignored


def test_describe_paragraph():
    text = cyclic_budget("canfd", 4000).describe()
    assert text == (
        "CAN FD 1 Mbit/s arbitration / 5 Mbit/s data, 11-bit ids, 8 + 8 byte payloads: command "
        "frame 56.6 us (49.2 us nominal), telemetry frame 56.6 us (49.2 us nominal); one shared "
        "bus carries 1 x (command + telemetry) per cycle: 113.2 us worst case (98.4 us without "
        "stuffing). At 4000 Hz the cyclic exchange uses 45.3% of the link and fits; the link "
        "carries at most 8834 Hz worst case (10163 Hz nominal)."
    )


def test_cli_bus_budget(capsys):
    assert main(["bus-budget", "--link", "can"]) == 0
    out = capsys.readouterr().out
    assert "135.0 us worst case" in out and "3704 Hz worst case" in out
    assert main(["bus-budget", "--link", "can", "--rate-hz", "4000"]) == 1
    captured = capsys.readouterr()
    assert "DOES NOT FIT" in captured.out
    assert captured.err.startswith("error: 4000 Hz cannot be carried on this link.")
    assert main(["bus-budget", "--link", "uart", "--baud", "3000000", "--rate-hz", "10000"]) == 0
    assert main(["bus-budget", "--link", "canfd", "--data-bitrate", "8000000",
                 "--rate-hz", "10000"]) == 0
    assert main(["bus-budget", "--link", "uart", "--baud", "0"]) == 2
    assert ("error: argument --baud: must be a finite number >= 300 and <= 1.6e+07, got '0'"
            in capsys.readouterr().err)
